import os

import pytest
from hypothesis import settings

# CI: the same examples every run, so that a red build is reproducible
settings.register_profile("ci", derandomize=True, deadline=None, print_blob=True)
if os.environ.get("CI"):
    settings.load_profile("ci")

from odfdist.model import load_scenario


@pytest.fixture(scope="session")
def paper():
    return load_scenario("paper")


@pytest.fixture(scope="session")
def paper_system(paper):
    return paper.system()
