"""README.md opens with the two commands, and .ci/run runs the test command exactly."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def readme_commands():
    return re.findall(r"```\n(.+?)\n```", (ROOT / "README.md").read_text())[:2]


def test_readme_opens_with_main_and_test_commands():
    main_cmd, test_cmd = readme_commands()
    assert "odfdist" in main_cmd and "pytest" in test_cmd
    assert main_cmd.startswith("python3 -m venv") and test_cmd.startswith("python3 -m venv")


def test_ci_runs_the_readme_test_command():
    _, test_cmd = readme_commands()
    assert test_cmd in (ROOT / ".ci" / "run").read_text().splitlines()


def test_the_python_example_runs_and_its_errors_lie_within_the_actual_sigma(capsys):
    """The README's API example: the ODF's final error against the simulated truth, over the
    1 sigma it reports (its gain's actual error covariance), is within 4 for every state."""
    import numpy as np

    code = re.search(r"```python\n(.+?)\n```", (ROOT / "README.md").read_text(), re.S).group(1)
    scope: dict = {}
    exec(compile(code, "README.md", "exec"), scope)
    out = capsys.readouterr().out
    assert "phiD" in out and "+-" in out
    normalized = (scope["x"][0] - scope["truth"].x[0]) * scope["setup"].S / scope["sigma"]
    assert np.all(np.abs(normalized) < 4), normalized
