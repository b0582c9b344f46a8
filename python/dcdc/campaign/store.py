"""A campaign's folder: its spec, plan and run records, read back and
checked on --resume. See dcdc.campaign."""

from __future__ import annotations

import json
import os
from pathlib import Path as FilePath
from typing import Any


from ..plan import Plan, load_plan
from ..jsonsafe import jsonable
from .spec import CampaignError, CampaignSpec, draw_run, plan_digest

FORMAT = "dcdc-campaign-1"
SPEC_FILE = "campaign-spec.json"
RUNS_FILE = "runs.jsonl"
AGGREGATE_FILE = "campaign.json"


# ---------------------------------------------------------------- files

def read_runs(path: FilePath) -> dict[int, dict[str, Any]]:
    """The records of runs.jsonl by run (the first of a run kept). A last
    line without its newline is a write cut short by a crash: it is cut off
    the file (that run is computed again). A bad complete line is a
    CampaignError naming the file and line."""
    if not path.exists():
        return {}
    data = path.read_bytes()
    complete, _, torn = data.rpartition(b"\n")
    if torn:
        with open(path, "r+b") as f:
            f.truncate(len(complete) + 1 if complete or data.startswith(b"\n") else 0)
    records: dict[int, dict[str, Any]] = {}
    for number, line in enumerate(complete.split(b"\n") if complete else [], start=1):
        if not line.strip():
            continue
        try:
            record = json.loads(line)
        except ValueError:
            raise CampaignError(f"{path}: line {number} is not a run record (not JSON)") from None
        if not isinstance(record, dict) or not isinstance(record.get("run"), int):
            raise CampaignError(f"{path}: line {number} is not a run record (no 'run')")
        records.setdefault(record["run"], record)
    return records


def _append_runs(path: FilePath, records: list[dict[str, Any]]) -> None:
    text = "".join(json.dumps(r, allow_nan=False, separators=(",", ":")) + "\n" for r in records)
    with open(path, "a", encoding="utf-8") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())


def _write_json(path: FilePath, value: Any) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(value, indent=2, allow_nan=False) + "\n", encoding="utf-8")
    os.replace(tmp, path)


def load_source(source: str | os.PathLike | Plan) -> Plan:
    """The plan of PLAN|SCENARIO: a Plan, a plan file (.npz), or a scenario
    (a TOML file or a built-in name), fitted as ``dcdc run`` fits it
    (random start, seed 1, repaired until it certifies)."""
    if isinstance(source, Plan):
        return source
    text = str(source)
    if text.endswith(".npz"):
        return load_plan(text)
    from ..plan import fit_plan
    from ..scenario import load_scenario

    return fit_plan(load_scenario(text), start="random", seed=1, certify="repair")


def _describe_plan(plan: Plan, source: str) -> dict[str, Any]:
    return {"source": source, "scenario": plan.scenario.name, "digest": plan_digest(plan),
            "agents": len(plan.agent_ids), "t0": plan.t0, "tf": plan.tf}


def _spec_differences(a: dict[str, Any], b: dict[str, Any], prefix: str = "") -> list[str]:
    out = []
    for key in sorted(set(a) | set(b)):
        va, vb = a.get(key), b.get(key)
        if isinstance(va, dict) and isinstance(vb, dict):
            out += _spec_differences(va, vb, f"{prefix}{key}.")
        elif va != vb:
            out.append(f"{prefix}{key} {va!r} there, {vb!r} now")
    return out


def prepare(source: str | os.PathLike | Plan, out_dir: str | os.PathLike, spec: CampaignSpec,
            resume: bool = False, write: bool = True) -> tuple[Plan, CampaignSpec, dict[str, Any], bool]:
    """Check the spec, load the plan and check DIR: a new campaign needs DIR
    new or empty; `resume` needs DIR's spec and plan to match (a scenario is
    not refitted: DIR's plan of it is used). Writes nothing (:func:`begin`
    does). Returns (plan, resolved spec, the spec file's content, whether
    DIR holds the campaign already). `write` False (``--only``) skips the
    checks of a campaign to come."""
    spec.check()
    out = FilePath(out_dir)
    spec_path = out / SPEC_FILE
    existing = None
    if spec_path.exists():
        try:
            existing = json.loads(spec_path.read_text(encoding="utf-8"))
        except ValueError as error:
            raise CampaignError(f"{spec_path}: not valid JSON: {error}") from None
        if existing.get("format") != FORMAT:
            raise CampaignError(f"{spec_path}: not a dcdc campaign (format {existing.get('format')!r})")
    if existing is not None and not resume and write:
        done = len(read_runs(out / RUNS_FILE))
        raise CampaignError(f"-o {out}: holds a campaign ({done} runs written): pass --resume to "
                            f"continue it, or choose another directory")
    if existing is None and write and out.exists() and any(
            not (f.name.startswith("run-") and f.name.endswith(".npz")) for f in out.iterdir()):
        raise CampaignError(f"-o {out}: the directory is not empty and holds no campaign; "
                            f"choose a new or empty directory")
    label = f"plan of scenario '{source.scenario.name}'" if isinstance(source, Plan) else str(source)
    is_scenario = not isinstance(source, Plan) and not str(source).endswith(".npz")
    if existing is not None and is_scenario and (out / "plan.npz").exists():
        # DIR's plan of this scenario, if it is the same scenario: no refit.
        from ..scenario import load_scenario

        plan = load_plan(out / "plan.npz")
        if plan.scenario.to_toml() != load_scenario(str(source)).to_toml():
            raise CampaignError(f"{source}: not the scenario of the campaign in {out}")
    else:
        plan = load_source(source)
    resolved = spec.resolved(plan)
    # Options the simulator refuses fail here, before anything is written or
    # any cluster starts: the first steps of run 0.
    from ..simulate import simulate

    simulate(plan, record_rate_hz=0.0, duration_s=min(plan.tf - plan.t0, 20.0 / resolved.rate_hz),
             **draw_run(plan, resolved, 0)["simulate"])
    content = {"format": FORMAT, "plan": _describe_plan(plan, label),
               "spec": resolved.to_dict()}
    if existing is not None:
        differences = _spec_differences(
            {"plan digest": existing.get("plan", {}).get("digest"), **existing.get("spec", {})},
            {"plan digest": content["plan"]["digest"], **content["spec"]})
        if differences:
            raise CampaignError(f"{spec_path}: this call's campaign differs from the one in {out}: "
                                + "; ".join(differences))
        content = existing
    return plan, resolved, content, existing is not None


def begin(out: FilePath, plan: Plan, content: dict[str, Any]) -> None:
    """Write a new campaign's plan.npz, certificate.json (the plan
    certificate) and campaign-spec.json into `out`."""
    out.mkdir(parents=True, exist_ok=True)
    plan.save(out / "plan.npz")
    _write_json(out / "certificate.json", jsonable(plan.certify()))
    _write_json(out / SPEC_FILE, content)


