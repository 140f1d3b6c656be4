"""The mutation run's sites and mutations (scripts/mutants.py), on a function written here."""
import pytest

from scripts.mutants import mutate, sites

SRC = '''
def f(x, y):
    if x < y:
        return -x + 2 * y
    return x ** 2 / 4.0

NOT_IN_A_FUNCTION = 1 + 1
'''


def test_sites_are_the_operators_and_constants_in_functions():
    kinds = sorted((k, d) for k, _, _, d, _ in sites(SRC))
    assert kinds == sorted([
        ("compare", "Lt -> LtE"), ("usub", "-x -> x"), ("binop", "Add -> Sub"), ("binop", "Mult -> Div"),
        ("const", "2 -> 4"), ("binop", "Pow -> Mult"), ("binop", "Div -> Mult"), ("const", "2 -> 4"),
        ("const", "4.0 -> 8.0")])


@pytest.mark.parametrize("desc,x,y,want", [
    ("Lt -> LtE", 2.0, 2.0, -2.0 + 4.0),      # x <= y now takes the first branch
    ("-x -> x", 1.0, 2.0, 1.0 + 4.0),
    ("Add -> Sub", 1.0, 2.0, -1.0 - 4.0),
    ("Mult -> Div", 1.0, 2.0, -1.0 + 1.0),
    ("Pow -> Mult", 3.0, 1.0, 3.0 * 2 / 4.0),
    ("Div -> Mult", 3.0, 1.0, 9.0 * 4.0),
])
def test_each_mutation_changes_what_it_says(desc, x, y, want):
    site = next(s for s in sites(SRC) if s[3] == desc)
    ns = {}
    exec(mutate(SRC, site), ns)
    assert ns["f"](x, y) == pytest.approx(want)
    exec(SRC, ns)
    assert ns["f"](x, y) != pytest.approx(want)   # the original differs there
