# The docs site: `pip install -e ".[docs]" && mkdocs serve` (or `mkdocs build --strict -d DIR`).
# Its home page is README.md and its protocol page protocol/README.md (mkdocs_hooks.py).
site_name: castsim
site_description: Co-simulation of a fly cast over Eclipse Zenoh
docs_dir: docs
theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
hooks:
  - mkdocs_hooks.py
markdown_extensions:
  - tables
  - admonition
  - pymdownx.superfences
  - toc:
      permalink: true
      # GitHub's anchors (no collapsed hyphens), so a link with #anchor works there and here
      slugify: !!python/object/apply:pymdownx.slugs.slugify {kwds: {case: lower}}
# --strict turns every warning into an error: a missing page, file or anchor fails the build
validation:
  nav:
    omitted_files: warn
    not_found: warn
    absolute_links: warn
  links:
    not_found: warn
    absolute_links: warn
    unrecognized_links: warn
    anchors: warn
nav:
  - Home: index.md
  - Using castsim:
      - Running a cast: README-running.md
      - Scenario keys: README-scenarios.md
      - Rods and lines: README-designer.md
      - Convergence: README-convergence.md
      - Looking at casts: README-outputs.md
      - The interactive page: README-views.md
      - Sweeps: README-sweeps.md
      - From Python: README-api.md
  - Results and models:
      - Results: README-results.md
      - The solvers: README-solvers.md
      - Coupling schemes: README-coupling.md
      - Compiled kernels: README-kernels.md
  - Deployment: README-deploy.md
  - Your own solver:
      - The kit: README-kit.md
      - Keys and messages: README-messages.md
      - The protocol: protocol.md
  - Decisions: README-decisions.md
  - Developing castsim: README-develop.md
