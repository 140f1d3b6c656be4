"""The results pages are generated from committed JSON: a page that disagrees with the JSON
it is made from fails here."""
from scripts import results_page


def test_results_page_matches_the_committed_fits():
    assert results_page.PAGE.read_text() == results_page.page(), \
        "docs/results.md is stale: run `make results-page`"


def test_readme_cluster_table_matches_the_committed_measurement():
    readme = results_page.README.read_text()
    assert readme == results_page.readme_text(readme), \
        "README.md's cluster table is stale: run `make results-page`"
