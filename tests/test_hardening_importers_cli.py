"""Issue 22, item 2: no tracebacks. A binary ``.usda`` is one line; anything unexpected is
``warpskin: internal error: <type>: <message>`` and exit 1 (``--debug`` shows the traceback);
Ctrl-C and SIGTERM keep their exits (130, 143)."""

from __future__ import annotations

import pytest

from warpskin.character import CharacterError
from warpskin.cli import main
from warpskin.importers import load_character


def _one_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


@pytest.mark.parametrize("content", [
    b"#usda 1.0\ndef Xform \"\xff\xfe\xc3\" {}\n",
    b"#usda 1.0\n" + bytes(range(256)) * 8,
])
def test_binary_file_named_usda_is_one_line(tmp_path, capsys, content):
    path = tmp_path / "binary.usda"
    path.write_bytes(content)
    with pytest.raises(CharacterError, match=r"binary\.usda: cannot open USD file"):
        load_character(path)
    assert main(["info", str(path)]) == 2
    line = _one_line(capsys)
    assert line.startswith(f"warpskin: error: {path}: cannot open USD file")


@pytest.fixture
def failing_info(monkeypatch):
    """``warpskin info`` raising what no one expects."""
    def fail(args):
        raise RuntimeError("boom\nsecond line")

    import warpskin.cli.info as info

    monkeypatch.setattr(info, "run", fail)


def test_unexpected_exception_is_one_line_and_exit_1(failing_info, capsys):
    assert main(["info", "x.off"]) == 1
    line = _one_line(capsys)
    assert line.startswith("warpskin: internal error: RuntimeError: boom second line")
    assert "--debug" in line and "Traceback" not in line


def test_debug_flag_shows_the_traceback(failing_info, capsys):
    assert main(["--debug", "info", "x.off"]) == 1
    err = capsys.readouterr().err
    assert "Traceback (most recent call last)" in err and "RuntimeError: boom" in err


@pytest.mark.parametrize("exception, code, text", [
    ("KeyboardInterrupt", 130, "warpskin: interrupted"),
    ("Terminated", 143, "warpskin: terminated"),
])
def test_interrupts_keep_their_exit_status(monkeypatch, capsys, exception, code, text):
    import warpskin.atomic
    import warpskin.cli.info as info

    error = getattr(warpskin.atomic, exception, None) or KeyboardInterrupt

    def stop(args):
        raise error()

    monkeypatch.setattr(info, "run", stop)
    assert main(["info", "x.off"]) == code
    assert _one_line(capsys) == text
