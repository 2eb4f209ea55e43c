"""The command line's answers to bad input, line for line as they were before the numerics named
their parameters instead of flags.

tests/data/golden/bad_input_expected.tsv was written by the code of commit 4563925 (its errors
held the flags themselves) from the commands of bad_input_commands.txt: for each, the exit status
and the whole of stderr.  The library now raises ```lat_deg```: ... and cli/flags.py prints the
flag in its place; every one of these lines must be what it was, word for word.
"""

from pathlib import Path

import pytest

from odfdist.cli import main

GOLDEN = Path(__file__).parent / "data" / "golden"


def expected_answers() -> list[tuple[str, int, str]]:
    rows = []
    for line in (GOLDEN / "bad_input_expected.tsv").read_text().splitlines():
        command, status, stderr = line.split("\t", 2)
        rows.append((command, int(status), stderr))
    return rows


@pytest.fixture(scope="module")
def nav_log(tmp_path_factory):
    path = tmp_path_factory.mktemp("golden") / "nav.csv"
    assert main(["imu-sim", str(path), "--lat-deg", "45", "--lon-deg", "10", "--height-m", "100",
                 "--duration-s", "120"]) == 0
    return path


def test_the_golden_file_covers_every_command():
    commands = [c for c in (GOLDEN / "bad_input_commands.txt").read_text().splitlines() if c and not c.startswith("#")]
    assert commands == [c for c, _, _ in expected_answers()]


@pytest.mark.parametrize("command, status, stderr", expected_answers(), ids=lambda v: v if isinstance(v, str) else "")
def test_a_bad_input_gets_the_same_line_as_before(command, status, stderr, nav_log, tmp_path, capsys):
    args = command.replace("{log}", str(nav_log)).replace("{tmp}", str(tmp_path)).split()
    capsys.readouterr()
    assert main(args) == status
    got = capsys.readouterr().err.strip().replace(str(tmp_path), "{tmp}").replace(str(nav_log.parent), "{tmp}")
    assert got == stderr
