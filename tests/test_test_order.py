"""The suite's own start order (conftest.LONGEST_FIRST): the listed longest tests exist and start first."""

import re

from conftest import LONGEST_FIRST, ROOT, start_rank


def test_every_listed_longest_test_is_defined_in_its_file():
    for nodeid in LONGEST_FIRST:
        path, name = nodeid.split("::")
        source = (ROOT / path).read_text()
        assert re.search(rf"^def {re.escape(name)}\(", source, re.M), f"{nodeid} is not defined: rename it in LONGEST_FIRST"


def test_the_collected_tests_start_in_rank_order(request):
    ranks = [start_rank(item) for item in request.session.items]
    assert ranks == sorted(ranks)
    here = [i for i, item in enumerate(request.session.items) if item.nodeid.startswith(LONGEST_FIRST[0])]
    assert not here or here[0] == 0  # whenever the longest test is collected, it is the first to start
