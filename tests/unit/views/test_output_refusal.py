"""No silent overwrite (issue 10 item 3) for export-foxglove, recover, plot and compare:
an existing output is refused before any work (exit 2, file untouched, the message
names it and --force) unless --force / -f; unwritable outputs are refused too."""
from __future__ import annotations

import os
import stat

import pytest

from castsim.protocol import codec
from castsim.views.cli import main
from castsim.recorder.synthetic import fake_cast
from castsim.recorder.writer import McapRecorder

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
MCAP_MAGIC = b"\x89MCAP0\r\n"
OLD = b"precious old content\n"


def record(path, run="c", windows=40):
    with McapRecorder(path, run=run) as rec:
        rec.add_scenario('name = "fake"\n', "fake")
        for suffix, msg in fake_cast(windows=windows, shape_every=10):
            rec.write(f"castsim/{run}/{suffix}", codec.encode(msg))
    return path


@pytest.fixture
def files(tmp_path):
    a = record(tmp_path / "a.mcap")
    b = record(tmp_path / "b.mcap")
    cut = tmp_path / "cut.mcap"  # an unfinalized recording, for recover
    cut.write_bytes(a.read_bytes()[:-300])
    return a, b, cut


def commands(a, b, cut, out):
    """Each command with ``out`` as its output (``out`` first, then the flag form)."""
    return {
        "export-foxglove": ["export-foxglove", str(a), "-o", str(out)],
        "recover": ["recover", str(cut), "-o", str(out)],
        "plot": ["plot", str(a), "-o", str(out)],
        "compare": ["compare", str(a), str(b), "-o", str(out)],
    }


@pytest.mark.parametrize("command", ["export-foxglove", "recover", "plot", "compare"])
def test_existing_output_refused_unless_force(files, tmp_path, capsys, command):
    a, b, cut = files
    out = tmp_path / ("existing.png" if command in ("plot", "compare") else "existing.mcap")
    out.write_bytes(OLD)
    mtime = out.stat().st_mtime_ns
    argv = commands(a, b, cut, out)[command]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert str(out) in err and "--force" in err and "exists" in err
    assert out.read_bytes() == OLD and out.stat().st_mtime_ns == mtime  # untouched
    for flag in ("-f", "--force"):
        out.write_bytes(OLD)
        assert main([*argv, flag]) == 0, capsys.readouterr().err
        data = out.read_bytes()
        assert data.startswith(PNG_MAGIC if command in ("plot", "compare") else MCAP_MAGIC)


@pytest.mark.parametrize("command", ["export-foxglove", "recover", "plot", "compare"])
def test_unwritable_outputs_refused(files, tmp_path, capsys, command):
    a, b, cut = files
    ro = tmp_path / "ro"
    ro.mkdir()
    os.chmod(ro, stat.S_IRUSR | stat.S_IXUSR)
    a_dir = tmp_path / "adir"
    a_dir.mkdir()
    try:
        for out, why in ((ro / "x.png", "not writable"), (a_dir, "is a directory"),
                         (tmp_path / "absent" / "x.png", "does not exist")):
            assert main(commands(a, b, cut, out)[command]) == 2, out
            err = capsys.readouterr().err
            assert str(out) in err and why in err
        assert list(ro.iterdir()) == [] and list(a_dir.iterdir()) == []
    finally:
        os.chmod(ro, stat.S_IRWXU)


def test_plot_default_output_and_empty_out(files, tmp_path, capsys):
    a, _, _ = files
    png = a.with_suffix(".png")
    png.write_bytes(OLD)
    assert main(["plot", str(a)]) == 2  # the default FILE.png is protected too
    assert str(png) in capsys.readouterr().err and png.read_bytes() == OLD
    assert main(["plot", str(a), "-o", ""]) == 2
    assert "empty path" in capsys.readouterr().err
    # a figure type matplotlib cannot write is refused before the work, not after it
    for bad in ("fig.out", "fig"):
        assert main(["plot", str(a), "-o", str(tmp_path / bad)]) == 2
        assert "unknown image type" in capsys.readouterr().err and not (tmp_path / bad).exists()
    # compare --out '' still means "no figure", nothing is checked or written
    assert main(["compare", str(a), str(a), "--out", ""]) == 0
