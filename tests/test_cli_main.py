"""The top-level command line: subcommand discovery and a quiet Warp start."""

import subprocess
import sys

from conftest import PROJECT_DATA, ROOT

from warpskin.cli import build_parser


def test_every_subcommand_is_discovered():
    parser = build_parser()
    commands = parser._subparsers._group_actions[0].choices  # argparse keeps them here
    assert {"bake", "scenes", "info", "preview", "smooth", "offset"} <= set(commands)


def test_cli_start_prints_no_driver_notice_and_keeps_stdout_clean():
    result = subprocess.run(
        [sys.executable, "-m", "warpskin", "info", str(PROJECT_DATA / "pig.off"), "--json"],
        capture_output=True, text=True, cwd=ROOT, check=False,
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith("{") and result.stdout.count("\n") == 1
    assert "NVIDIA CUDA driver" not in result.stderr
