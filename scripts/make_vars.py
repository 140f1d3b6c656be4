"""The one-line message for a make variable that failed the Makefile's checks.

The Makefile decides validity itself, at parse time, with make's own functions; this
helper only words the refusal, naming the variable, the value as typed (``repr``, so a
newline or a space shows) and the valid choices (for ``CASE``, the nearest names).
Standard library only: it runs before the project's environment exists.
"""
import difflib
import sys

RULES = {
    "CASE": "a case file dem_cases/cases/<name>.toml or a run directory <RUNS>/<name>/ "
            "holding case.json, named by the pattern [a-z0-9][a-z0-9._-]*",
    "NP": "a positive integer (the number of MPI ranks)",
    "RUNS": "a relative path inside the repository, not reference/, .git/ or a folder "
            "above them, of the characters [A-Za-z0-9._/-] (RUNS_ANYWHERE=1 allows an "
            "absolute path)",
    "MATERIAL": "a calibration file dem_cases/calibration/<name>.toml",
}


def message(name: str, value: str, choices: list[str]) -> str:
    line = f"error: {name}={value!r} is not valid: {name} must be {RULES.get(name, 'valid')}"
    if choices:
        near = difflib.get_close_matches(value, choices, n=4, cutoff=0.4)
        if near:
            line += f"; nearest: {', '.join(near)}"
        else:
            first = "demo" if "demo" in choices else sorted(choices)[0]
            line += f"; {len(set(choices))} valid, e.g. {first} (make help lists them)"
    return line


if __name__ == "__main__":
    print(message(sys.argv[1], sys.argv[2], sys.argv[3:]))
