"""The results pages are generated from committed JSON: a page that disagrees with the JSON
it is made from fails here."""
from scripts import results_page


def test_results_page_matches_the_committed_fits():
    assert results_page.PAGE.read_text() == results_page.page(), \
        "docs/results.md is stale: run `make results-page`"
