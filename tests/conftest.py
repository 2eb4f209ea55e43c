import pytest

from odfdist.model import load_scenario


@pytest.fixture(scope="session")
def paper():
    return load_scenario("paper")


@pytest.fixture(scope="session")
def paper_system(paper):
    return paper.system()
