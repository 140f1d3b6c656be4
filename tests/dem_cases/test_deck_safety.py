"""Strings of a case file never become LIGGGHTS commands: the deck executes `shell` lines,
and case files are shared between people."""
import shutil
import string
import subprocess
from dataclasses import replace
from pathlib import Path

import pytest

from dem_cases.case import CaseError, load_case, parse_case
from dem_cases.render import TEMPLATE, DeckError, check_deck, deck_text, render, render_template

ROOT = Path(__file__).resolve().parents[2]
CASE = ROOT / "dem_cases" / "cases" / "ci-tiny.toml"
ATTACK = "tiny silo\nshell touch pwned"


def with_description(text: str) -> str:
    src = CASE.read_text()
    start = src.index("description = ")
    end = src.index("\n", start)
    return src[:start] + "description = " + text + src[end:]


def test_description_with_a_newline_is_refused():
    with pytest.raises(CaseError, match=r"case\.description = .*one line of printable ASCII"):
        parse_case(with_description('"tiny silo\\nshell touch pwned"'))
    # the same through a TOML multi-line string
    with pytest.raises(CaseError, match=r"case\.description"):
        parse_case(with_description('"""tiny silo\nshell touch pwned"""'))


@pytest.mark.parametrize("ch", ["\r", "\t", "\x00", "\u2028", "\x85", "&", "\u00e9"])
def test_description_control_and_non_ascii_characters_are_refused(ch):
    with pytest.raises(CaseError, match=r"case\.description"):
        parse_case(with_description(repr_toml(f"tiny {ch} silo")))


def repr_toml(s: str) -> str:
    return '"' + "".join(c if " " <= c <= "~" and c not in '"\\' else f"\\u{ord(c):04x}" for c in s) + '"'


def test_description_length_is_bounded():
    with pytest.raises(CaseError, match=r"case\.description: 201 characters; allowed range is \[0, 200\]"):
        parse_case(with_description('"' + "x" * 201 + '"'))


@pytest.mark.parametrize("name", ["Demo", "../demo", "demo\nshell x", "demo case", "-demo", "a" * 65, ""])
def test_bad_case_names_are_refused(name):
    src = CASE.read_text().replace('name = "ci-tiny"', f"name = {repr_toml(name)}")
    with pytest.raises(CaseError, match=r"case\.name = .*allowed are 1-64 characters of a-z, 0-9"):
        parse_case(src)


def test_name_must_match_the_file_name(tmp_path):
    f = tmp_path / "other-name.toml"
    f.write_text(CASE.read_text())
    with pytest.raises(CaseError, match=r"case\.name = 'ci-tiny': must match the file name 'other-name\.toml'"):
        load_case(f)


def test_renderer_keeps_an_unvalidated_description_inside_its_comment():
    """Even a Case built around the validator renders the attack as comment text."""
    case = load_case(CASE)
    params = {**case.params, "case": {**case.params["case"], "description": ATTACK}}
    bad = replace(case, params=params)
    deck = deck_text(bad)
    assert not any(line.split()[:1] == ["shell"] for line in deck.splitlines())
    clean = deck_text(case)
    # the deck has exactly the lines of the clean deck (the description changes one comment)
    assert len(deck.splitlines()) == len(clean.splitlines())
    assert "# Case ci-tiny: tiny silo?shell touch pwned" in deck


def test_a_shell_line_is_refused_whatever_produced_it():
    with pytest.raises(DeckError, match="line 2 is a shell command"):
        check_deck("# ok\n  shell touch x\n")
    with pytest.raises(DeckError, match=r"value of @\{v\} spans lines"):
        render_template("variable a equal @{v}\n", {"v": "1\nshell touch x"})


@pytest.mark.dem
@pytest.mark.skipif(shutil.which("liggghts") is None, reason="liggghts not installed (make deps)")
def test_attack_does_not_run_in_liggghts(tmp_path):
    """The exact attack, run by LIGGGHTS itself: the old rendering (the description pasted
    into the template) executes it, the harness's does not. The deck stops at its first
    stage test (no -var stage), after the comment lines have been read."""
    case = load_case(CASE)
    params = {**case.params, "case": {**case.params["case"], "description": ATTACK}}
    naive = tmp_path / "naive"
    naive.mkdir()

    class At(string.Template):
        delimiter = "@"
    text = At(TEMPLATE.read_text()).safe_substitute(name="ci-tiny", description=ATTACK)
    (naive / "in.silo").write_text(text)
    subprocess.run(["liggghts", "-in", "in.silo"], cwd=naive, capture_output=True, timeout=60)
    assert (naive / "pwned").exists()          # the attack is real

    safe = tmp_path / "safe"
    render(replace(case, params=params), safe)
    # line-buffered: the deck's error aborts LIGGGHTS, which loses a block-buffered stdout
    p = subprocess.run(["stdbuf", "-oL", "liggghts", "-echo", "screen", "-in", "in.silo"], cwd=safe, capture_output=True, text=True,
                       errors="replace", timeout=60)
    assert "LIGGGHTS (Version" in p.stdout      # LIGGGHTS read the deck,
    assert "tiny silo?shell touch pwned" in p.stdout  # its comment line among the rest
    assert not (safe / "pwned").exists()
