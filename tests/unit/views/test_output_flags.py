"""Every verb that writes a file takes it as ``-o/--out FILE`` (``-o/--out-dir DIR`` for a
directory), as its help says; the older positional outputs of export-foxglove, export-csv and
recover still work with a deprecation note, and a missing or doubled output is a usage error
(exit 2) naming -o/--out. Real invocations of the CLI on a synthetic recording."""
from __future__ import annotations

import re

import pytest

from castsim.protocol import codec
from castsim.recorder.reader import Recording
from castsim.recorder.synthetic import fake_cast
from castsim.recorder.writer import McapRecorder
from castsim.services.cli import main

# verb -> the option string its help must show for its output
WRITERS = {"run": "-o FILE.mcap, --out FILE.mcap", "plot": "-o PNG, --out PNG", "compare": "-o PNG, --out PNG",
           "view": "-o FILE.html, --out FILE.html", "animate": "-o OUT.gif|OUT.mp4, --out OUT.gif|OUT.mp4",
           "export-foxglove": "-o OUT.mcap, --out OUT.mcap", "recover": "-o OUT.mcap, --out OUT.mcap",
           "export-csv": "-o DIR, --out-dir DIR", "sweep": "-o DIR, --out-dir DIR",
           "validate": "--plot FILE, -o FILE, --out FILE", "rod-info": "--plot OUT.png, -o OUT.png, --out OUT.png"}


def _help(capsys, *verb: str) -> str:
    with pytest.raises(SystemExit) as exc:
        main([*verb, "--help"])
    assert exc.value.code == 0
    return re.sub(r"\s+", " ", capsys.readouterr().out)


@pytest.mark.parametrize("verb", sorted(WRITERS))
def test_the_help_of_every_writing_verb_shows_its_o_option(capsys, verb):
    assert WRITERS[verb] in _help(capsys, verb)


def test_scenarios_copy_takes_o_too(tmp_path, capsys):
    assert "-o FILE, --out FILE" in _help(capsys, "scenarios", "copy")
    assert main(["scenarios", "copy", "rigid", "-o", str(tmp_path / "a.toml")]) == 0
    assert main(["scenarios", "copy", "rigid", str(tmp_path / "b.toml")]) == 0  # cp-like, not deprecated
    assert "deprecated" not in capsys.readouterr().err
    assert (tmp_path / "a.toml").read_text() == (tmp_path / "b.toml").read_text()


@pytest.fixture
def rec(tmp_path):
    path = tmp_path / "c.mcap"
    with McapRecorder(path, run="c") as r:
        r.add_scenario('name = "fake"\n', "fake")
        for suffix, msg in fake_cast(windows=20, shape_every=10):
            r.write(f"castsim/c/{suffix}", codec.encode(msg))
    cut = tmp_path / "cut.mcap"   # unfinalized, for recover
    cut.write_bytes(path.read_bytes()[:-300])
    return path, cut


@pytest.mark.parametrize("verb", ["export-foxglove", "export-csv", "recover"])
def test_o_writes_the_positional_is_deprecated_and_a_missing_or_double_output_is_refused(tmp_path, capsys, rec, verb):
    src = str(rec[1] if verb == "recover" else rec[0])
    new, old = (tmp_path / "new", tmp_path / "old") if verb == "export-csv" else \
        (tmp_path / "new.mcap", tmp_path / "old.mcap")
    assert main([verb, src, "-o", str(new)]) == 0
    assert "deprecated" not in capsys.readouterr().err
    assert main([verb, src, str(old)]) == 0
    assert f"castsim {verb}: note: the positional output is deprecated, write -o {old}" in capsys.readouterr().err
    for out in (new, old):
        if verb == "export-csv":
            assert sorted(p.name for p in out.iterdir()) == sorted(p.name for p in new.iterdir()) != []
        else:
            assert Recording.open(out).finalized
    for argv, why in (([verb, src], "the output is missing: give it as -o/--out"),
                      ([verb, src, str(tmp_path / "both"), "-o", str(tmp_path / "both2")], "give the output once")):
        with pytest.raises(SystemExit) as exc:   # a usage error: the verb's usage, exit 2
            main(argv)
        err = capsys.readouterr().err
        assert exc.value.code == 2 and f"usage: castsim {verb}" in err and why in err, err
    assert not (tmp_path / "both").exists() and not (tmp_path / "both2").exists()
