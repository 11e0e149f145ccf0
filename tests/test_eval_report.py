"""The reproduction report: verdict rules on known figures, the page's shape, the summary."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from uwloc.errors import UwlocError
from uwloc.eval import report as rp
from uwloc.eval import reproduce
from uwloc.eval.claims import CLAIMS

ROOT = Path(__file__).resolve().parent.parent
SPECS = {"riskrl_paper": "riskrl", "riskrl_budget": "bp:2,c={c}", "baserl": "baserl"}


def agg(setting: str, spec: str, success: float, n: int = 100, locs: float = 10.0,
        verdict: str = "holds", c_hat: float = 0.4) -> dict[str, Any]:
    from uwloc.stats import wilson_interval

    k = round(success * n)
    return {"setting": setting, "spec": spec, "episodes": n, "success_rate": k / n,
            "success_ci95": list(wilson_interval(k, n)), "failure_rate": 1 - k / n,
            "failure_ci95": list(wilson_interval(n - k, n)), "timeout_rate": 0.0,
            "mean_localizations": locs, "std_localizations": 2.0, "mean_steps": 60.0,
            "c_hat": c_hat, "constraint_verdict": verdict, "constraint_confidence": 0.99,
            "predicted_failure_rate": 1 - k / n, "ledger_flag": "ok",
            "decision_ms_median": 0.2, "decision_ms_p99": 0.5}


def summary(**sections: dict[str, Any]) -> dict[str, Any]:
    return {"budget": "quick", "specs": SPECS, "particles": 100, "workers": 2, "cores": 2,
            "command": "python scripts/reproduce_paper.py --quick", "started": "now",
            "wall_s": 60.0, "sections": sections}


def harbours(riskrl: float, rival: float, n: int = 100) -> dict[str, Any]:
    return {"aggregates": [agg(h, s, v, n) for h in ("train", "chesapeake", "st_thomas")
                           for s, v in (("riskrl", riskrl), ("m3xl", rival),
                                        ("static:1", 1.0))]}


def test_harbour_rule_follows_the_papers_gap() -> None:
    claim = next(c for c in CLAIMS if c.key == "baselines_harbours")
    assert rp.judge(claim, summary(baselines=harbours(0.6, 0.3)))[0] == rp.HOLDS
    # RiskRL ahead, but by less than 26 points: direction only
    assert rp.judge(claim, summary(baselines=harbours(0.6, 0.5)))[0] == rp.CAVEAT
    # a heuristic beats it (the floor static:1 is not a rival)
    verdict, why = rp.judge(claim, summary(baselines=harbours(0.6, 0.9)))
    assert verdict == rp.FAILS and "m3xl" in why
    # behind on five episodes: against the claim, but nothing is shown
    assert rp.judge(claim, summary(baselines=harbours(0.6, 0.8, n=5)))[0] == rp.UNDECIDED


def test_risk_rule_wants_fewer_localizations_as_the_budget_grows() -> None:
    claim = next(c for c in CLAIMS if c.key == "risk_sweep")
    down = {"aggregates": [agg(f"c_hat={c}", "x", 1 - c / 2, locs=20 - 20 * c, c_hat=c)
                           for c in (0.1, 0.3, 0.5)]}
    assert rp.judge(claim, summary(risk_sweep=down))[0] == rp.HOLDS
    up = {"aggregates": [agg(f"c_hat={c}", "x", 0.9, locs=10 * c, c_hat=c)
                         for c in (0.1, 0.3, 0.5)]}
    assert rp.judge(claim, summary(risk_sweep=up))[0] == rp.FAILS


def test_a_violated_constraint_is_never_a_pass() -> None:
    claim = next(c for c in CLAIMS if c.key == "test_maps")
    rows = [agg("gen:2000", "riskrl", 0.8), agg("gen:2001", "riskrl", 0.3, verdict="violated")]
    verdict, why = rp.judge(claim, summary(test_maps={"aggregates": rows}))
    assert verdict == rp.FAILS and "gen:2001" in why


def test_missing_or_failed_experiments_are_reported_not_run() -> None:
    claim = next(c for c in CLAIMS if c.key == "heatmaps")
    assert rp.judge(claim, summary())[0] == rp.NOT_RUN
    broken = summary(heatmaps={"error": "Traceback\nValueError: boom"})
    assert rp.judge(claim, broken) == (rp.NOT_RUN, "ValueError: boom")


def test_the_per_c_sweep_is_opt_in_trains_paper_policies_and_is_kept(tmp_path: Path) -> None:
    claim = next(c for c in CLAIMS if c.key == "risk_sweep_per_c")
    assert rp.judge(claim, summary())[0] == rp.OPT_IN
    budget = reproduce.BUDGETS["full"]
    opts = reproduce.ex.RunOptions(tmp_path)
    plain = [n for n, _ in reproduce.experiments(budget, reproduce.Specs(), opts, 100, False)]
    per_c = [n for n, _ in reproduce.experiments(budget, reproduce.Specs(), opts, 100, True)]
    assert "risk_sweep_per_c" not in plain and set(per_c) - set(plain) == {"risk_sweep_per_c"}
    assert budget.train_args[:2] == ("--preset", "paper")  # the paper's protocol
    with pytest.raises(UwlocError, match="--train-per-c"):
        reproduce.reproduce("quick", opts, only=("risk_sweep_per_c",))
    (tmp_path / "baselines").mkdir()
    (tmp_path / "baselines" / "episodes.jsonl").write_text("{}\n")
    with pytest.raises(UwlocError, match="already holds results of baselines"):
        reproduce.reproduce("quick", opts, only=("baselines", "episode"))
    with pytest.raises(UwlocError, match="--train-minutes"):
        reproduce.reproduce("quick", opts, train_per_c=True, train_minutes=0.0)


def test_a_whole_run_keeps_the_opt_in_sweep_and_a_partial_run_refreshes() -> None:
    per_c = {"aggregates": [], "per_c_training": True}
    kept = {"budget": "full", "sections": {"baselines": {"old": 1}, "risk_sweep_per_c": per_c}}
    whole = {"budget": "full", "sections": {"baselines": {"new": 1}}}
    merged = reproduce.merge_kept(whole, kept, partial=False)
    assert merged is not None and merged["sections"] == {"baselines": {"new": 1},
                                                         "risk_sweep_per_c": per_c}
    other_budget = {"budget": "quick", "sections": {}}
    assert reproduce.merge_kept(other_budget, kept, partial=False) == other_budget
    assert reproduce.merge_kept(other_budget, kept, partial=True) is None
    part = {"budget": "full", "sections": {"episode": {"e": 1}}}
    refreshed = reproduce.merge_kept(part, kept, partial=True)
    assert refreshed is not None and set(refreshed["sections"]) == {
        "baselines", "risk_sweep_per_c", "episode"}


def test_every_claim_has_a_rule_and_a_section_on_the_page(tmp_path: Path) -> None:
    assert {c.key for c in CLAIMS} == set(rp.RULES)
    page = rp.render(summary(baselines=harbours(0.6, 0.3)), tmp_path, draft=True)
    assert "**DRAFT**" in page
    for claim in CLAIMS:
        assert f"## {claim.title}" in page
    assert page.count("| ledger |") >= 2  # predicted failure beside the measured one
    assert "not run" in page and "holds" in page


def test_training_record_reads_the_shipped_curve() -> None:
    rec = reproduce.training_record("riskrl")
    assert rec["algo"] == "riskrl" and rec["wall_s"] > 0 and rec["env_steps"] > 0
    assert reproduce.policy_folder("riskrl:paper").name == "riskrl_paper"
    assert reproduce.policy_folder("riskrl:c=0.2").name == "riskrl_train"
    assert "error" in reproduce.training_record("m3xl")


def test_budget_aware_template_needs_the_budget() -> None:
    assert reproduce.Specs(riskrl_budget="bp:2,c={c}").budget_aware(0.2) == "bp:2,c=0.2"
    with pytest.raises(UwlocError, match=r"\{c\}"):
        reproduce.Specs(riskrl_budget="riskrl")
    with pytest.raises(UwlocError, match="unknown experiment"):
        reproduce.reproduce("quick", reproduce.ex.RunOptions(Path("/nonexistent")),
                            only=("nope",))


@pytest.mark.slow
def test_quick_reproduction_runs_end_to_end_with_stand_ins(tmp_path: Path) -> None:
    """The lead's command on the quick budget, with planners that exist on every branch."""
    cmd = [sys.executable, "scripts/reproduce_paper.py", "--quick", "--paper-spec", "riskrl",
           "--riskrl-spec", "bp:2,c={c}", "--out", str(tmp_path / "out"), "--images",
           str(tmp_path / "img"), "--report", str(tmp_path / "r.md"), "--summary",
           str(tmp_path / "s.json"), "--workers", "2", "--quiet"]
    subprocess.run(cmd, cwd=ROOT, check=True, env={"PYTHONPATH": str(ROOT), "PATH": ""})
    page = (tmp_path / "r.md").read_text()
    summary_rows = page.split("## Summary")[1].split("\n## ")[0]
    # every claim ran but the opt-in one (the per-c_hat training, its own command)
    assert "**DRAFT**" in page and f"**{rp.NOT_RUN}**" not in summary_rows
    assert summary_rows.count(f"**{rp.OPT_IN}**") == 1
    assert all(p.stat().st_size < reproduce.IMAGE_LIMIT_BYTES
               for p in (tmp_path / "img").glob("*.png"))
    rebuilt = subprocess.run([*cmd[:2], "--report-only", "--summary", str(tmp_path / "s.json"),
                              "--report", str(tmp_path / "again.md")], cwd=ROOT, check=True,
                             env={"PYTHONPATH": str(ROOT), "PATH": ""})
    assert rebuilt.returncode == 0
    assert (tmp_path / "again.md").read_text() == page
