"""mkdocs hook: the site's home page is README.md and its protocol page protocol/README.md,
read from where they live (one source each), their relative links rewritten for docs/."""
from __future__ import annotations

import re
from pathlib import Path

from mkdocs.structure.files import File

#: site page -> the repository file it is made from
SOURCES = {"index.md": "README.md", "protocol.md": "protocol/README.md"}
#: (pattern, replacement) per page kind: a link as GitHub resolves it -> the same page in the site
LINKS = {
    "index.md": ((r"\]\(docs/", "]("), (r"\]\(protocol/README\.md", "](protocol.md")),
    "protocol.md": ((r"\]\(\.\./docs/", "]("), (r"\]\(\.\./README\.md", "](index.md")),
    "": ((r"\]\(\.\./README\.md", "](index.md"), (r"\]\(\.\./protocol/README\.md", "](protocol.md")),
}


def on_files(files, config):
    """Add the pages made from README.md and protocol/README.md."""
    root = Path(config.config_file_path).parent
    for page, source in SOURCES.items():
        files.append(File.generated(config, page, content=(root / source).read_text(encoding="utf-8")))
    return files


def on_page_markdown(markdown, page, config, files):
    """A link written for GitHub (relative to the file in the repository) -> the site's page."""
    for pattern, repl in LINKS.get(page.file.src_uri, LINKS[""]):
        markdown = re.sub(pattern, repl, markdown)
    return markdown
