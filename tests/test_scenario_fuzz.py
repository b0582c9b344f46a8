"""Bad input never crashes (issue 13): mutated scenario files either load,
plan and certify, or are refused with a ScenarioError naming the file.

The seeds are the built-in paper scenario (as written, and normalised with
every [fit] key) and the examples; each mutation deletes, duplicates or
truncates lines, or replaces a value by NaN, infinity, a huge or negative
number, zero, or a value of the wrong type. Each case runs in its own
interpreter, so a segmentation fault, an abort or a hang fails the test
with the scenario that caused it instead of killing the run.

DCDC_FUZZ_EXAMPLES=N runs N cases instead of the suite's 60 and prints how
many loaded and how many were refused (`pytest -s`).
"""

import os
import re
import subprocess
import sys
from collections import Counter
from importlib import resources
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import dcdc

EXAMPLES = int(os.environ.get("DCDC_FUZZ_EXAMPLES", "60"))
TIMEOUT_S = 60
EXIT_REFUSED = 3

# Loads, then plans (a few iterations: the fit's guards, not its optimum,
# are under test) and certifies; exit 3 for a ScenarioError, anything else
# (a traceback, a signal) is a failure.
DRIVER = r"""
import sys
from dcdc.scenario import ScenarioError, load_scenario
try:
    scenario = load_scenario(sys.argv[1])
except ScenarioError as error:
    print(error)
    sys.exit(3)
from dcdc.plan import fit_options, fit_plan
options = fit_options(scenario)
options.max_iterations = min(options.max_iterations, 5)
try:
    plan = fit_plan(scenario, options=options)
except ScenarioError as error:  # e.g. an objective whose every weight is zero
    print(error)
    sys.exit(3)
certificate = plan.certify()
print("loaded", scenario.team.size, plan.report["termination"], certificate["safe"])
"""


def _seeds():
    root = Path(__file__).resolve().parent.parent
    paper = (resources.files("dcdc.scenarios") / "paper.toml").read_text()
    seeds = [("paper", paper), ("paper (normalised)", dcdc.load_scenario("paper").to_toml())]
    for path in sorted((root / "examples").glob("*.toml")):
        seeds.append((path.name, path.read_text()))
    return seeds


SEEDS = _seeds()
VALUES = ["nan", "inf", "-inf", "1e308", "-1e308", "999999999999", "-999999999999", "0", "0.0",
          "-1", "-0.5", "1e-300", '"text"', '""', '"all"', "[]", "[1, 2]", "[1.0, nan, 0.0]",
          "[[1.0, 2.0, 3.0]]", "true", "false", "{}", "{ a = 1 }"]
NUMBERS = ["nan", "inf", "-inf", "1e308", "-1e308", "999999999999", "-999999999999", "0", "0.0",
           "-1", "true", '"x"']
NUMBER = re.compile(r"(?<![\w.])-?\d+(\.\d+)?([eE][-+]?\d+)?")
ASSIGNMENT = re.compile(r"^(\s*[A-Za-z_][A-Za-z0-9_]*\s*=\s*)([^#]*)")


@st.composite
def mutated(draw):
    """(seed name, mutated TOML text, what was done)."""
    name, text = draw(st.sampled_from(SEEDS))
    lines = text.splitlines()
    done = []
    for _ in range(draw(st.integers(1, 3))):
        if not lines:
            break
        keyed = [n for n, line in enumerate(lines) if ASSIGNMENT.match(line)]
        op = draw(st.sampled_from(["delete", "duplicate", "truncate", "value", "value", "number",
                                   "negate"]))
        if op in ("value", "number", "negate") and keyed:
            n = draw(st.sampled_from(keyed))
        else:
            n = draw(st.integers(0, len(lines) - 1))
        line = lines[n]
        if op == "delete":
            del lines[n]
        elif op == "duplicate":
            lines.insert(n, line)
        elif op == "truncate":
            lines[n] = line[:draw(st.integers(0, max(0, len(line) - 1)))]
        elif op == "value" and ASSIGNMENT.match(line):
            lines[n] = ASSIGNMENT.match(line).group(1) + draw(st.sampled_from(VALUES))
        elif op in ("number", "negate"):
            numbers = list(NUMBER.finditer(line))
            if not numbers:
                continue
            m = numbers[draw(st.integers(0, len(numbers) - 1))]
            new = draw(st.sampled_from(NUMBERS)) if op == "number" else \
                m.group(0)[1:] if m.group(0).startswith("-") else "-" + m.group(0)
            lines[n] = line[:m.start()] + new + line[m.end():]
        else:
            continue
        if op == "delete":
            done.append(f"delete line {n + 1}: {line!r}")
        else:
            done.append(f"{op} line {n + 1}: {line!r} -> {lines[n]!r}")
    return name, "\n".join(lines) + "\n", done


def test_mutated_scenarios_load_or_are_refused(tmp_path):
    driver = tmp_path / "driver.py"
    driver.write_text(DRIVER)
    scenario = tmp_path / "mutated.toml"
    outcomes = Counter()

    @settings(max_examples=EXAMPLES, deadline=None, derandomize=True, database=None,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
    @given(mutated())
    def check(case):
        name, text, done = case
        scenario.write_text(text)
        what = f"seed {name}, {'; '.join(done) or 'unchanged'}"
        try:
            result = subprocess.run([sys.executable, str(driver), str(scenario)],
                                    capture_output=True, text=True, timeout=TIMEOUT_S,
                                    stdin=subprocess.DEVNULL)
        except subprocess.TimeoutExpired:
            pytest.fail(f"no answer in {TIMEOUT_S} s ({what})")
        if result.returncode == 0:
            outcomes["loaded, planned, certified"] += 1
        elif result.returncode == EXIT_REFUSED:
            assert result.stdout.startswith(str(scenario)), (what, result.stdout)
            outcomes["refused"] += 1
        else:
            pytest.fail(f"exit {result.returncode} ({what}):\n{result.stderr[-3000:]}")

    check()
    total = sum(outcomes.values())
    if "DCDC_FUZZ_EXAMPLES" in os.environ:
        print(f"\n{total} mutated scenarios: {dict(outcomes)}")
    # Both outcomes occur: the mutations reach past the TOML parser.
    assert outcomes["refused"] > 0 and outcomes["loaded, planned, certified"] > 0, outcomes
