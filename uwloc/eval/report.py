"""``docs/reproduction.md`` written from a reproduction summary (:mod:`uwloc.eval.reproduce`).

One section per claim of :data:`uwloc.eval.claims.CLAIMS`: the paper's statement, our table
and figures, the command, and a verdict from a coded rule (intervals, trends, the constraint
verdicts) plus the claim's hand-written caveat. Nothing here runs an episode, so the report
is rebuilt in a second from a summary (``reproduce_paper.py --report-only``).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

from uwloc.atomic import atomic_write_text
from uwloc.eval.claims import CLAIMS, Claim
from uwloc.eval.plots import localization_ci95
from uwloc.eval.table import TABLE_NOTE, markdown_table

HOLDS, CAVEAT, FAILS, NOT_RUN = "holds", "holds with a caveat", "does not hold", "not run"
UNDECIDED = "undecided (too few episodes)"  # against the claim's direction, not significantly
OPT_IN = "opt-in, not run"  # an experiment a plain run leaves out on purpose (slow training)
EXCLUDED_RIVALS = ("static:1",)  # the floor is a bound, not a rival
PAPER_GAP = 0.26  # "at least 26 %" (percentage points, see paper_claims.md section 5)
RL_DECISION_MS = 20.0
PAPER_TRAINING_H = {"baserl": 8.0, "riskrl": 12.0}

Rule = Callable[[dict[str, Any], dict[str, Any]], tuple[str, str]]


def _by(section: dict[str, Any], setting: str, spec: str) -> dict[str, Any] | None:
    return next((a for a in section.get("aggregates", [])
                 if a["setting"] == setting and a["spec"] == spec), None)


def _pct(x: float) -> str:
    return f"{100 * x:.0f} %"


def _ci(a: dict[str, Any], rate: str = "success") -> str:
    lo, hi = a[f"{rate}_ci95"]
    return f"{_pct(a[f'{rate}_rate'])} [{_pct(lo)}, {_pct(hi)}]"


def _constraint(verdicts: list[str]) -> str:
    """The worst of some constraint verdicts as a report verdict."""
    if "violated" in verdicts:
        return FAILS
    return HOLDS if all(v == "holds" for v in verdicts) else CAVEAT


def _worst(*verdicts: str) -> str:
    order = (HOLDS, CAVEAT, UNDECIDED, FAILS)
    return max(verdicts, key=order.index)


def _rivals(section: dict[str, Any], setting: str, mine: set[str]) -> list[dict[str, Any]]:
    return [a for a in section["aggregates"] if a["setting"] == setting
            and a["spec"] not in mine and a["spec"] not in EXCLUDED_RIVALS]


def _riskrl_specs(summary: dict[str, Any]) -> set[str]:
    specs = summary["specs"]
    template = specs["riskrl_budget"]
    return {specs["riskrl_paper"], *(template.format(c=f"{c:g}") for c in (0.4,))}


def gap_verdict(me: dict[str, Any], rival: dict[str, Any], gap: float = PAPER_GAP) -> str:
    """``me`` beats ``rival`` in success by at least ``gap``: holds when the point estimates
    do and the intervals are apart; does not hold when even the ends of the intervals most
    in its favour differ by less; else a caveat where ``me`` leads, undecided where it does
    not (too few episodes to tell)."""
    lead = me["success_rate"] - rival["success_rate"]
    if lead >= gap and me["success_ci95"][0] > rival["success_ci95"][1]:
        return HOLDS
    if me["success_ci95"][1] - rival["success_ci95"][0] < gap:
        return FAILS
    return CAVEAT if lead > 0 else UNDECIDED


def rule_train(summary: dict[str, Any], section: dict[str, Any]) -> tuple[str, str]:
    spec = summary["specs"]["riskrl_paper"]
    me = _by(section, "train", spec)
    if me is None:
        return NOT_RUN, f"{spec} did not run on train"
    verdict = _constraint([me["constraint_verdict"]])
    similar = []
    for other in ("m2xl", "m3xl"):
        them = _by(section, "train", other)
        if them is not None:
            overlap = (me["success_ci95"][0] <= them["success_ci95"][1]
                       and them["success_ci95"][0] <= me["success_ci95"][1])
            similar.append(overlap)
            if not overlap:
                verdict = _worst(verdict, CAVEAT)
    why = (f"{spec}: failure {_ci(me, 'failure')} against c_hat {me['c_hat']:g} "
           f"({me['constraint_verdict']}); success {_ci(me)}, "
           f"{'within' if all(similar) else 'not within'} the intervals of M2xL / M3xL")
    return verdict, why


def rule_harbours(summary: dict[str, Any], section: dict[str, Any]) -> tuple[str, str]:
    spec = summary["specs"]["riskrl_paper"]
    verdicts, parts = [], []
    for harbour in ("chesapeake", "st_thomas"):
        me = _by(section, harbour, spec)
        rivals = _rivals(section, harbour, _riskrl_specs(summary))
        if me is None or not rivals:
            return NOT_RUN, f"{spec} or its rivals did not run on {harbour}"
        best = max(rivals, key=lambda a: a["success_rate"])
        gap = me["success_rate"] - best["success_rate"]
        verdicts.append(gap_verdict(me, best))
        verdicts.append(_constraint([me["constraint_verdict"]]))
        parts.append(f"{harbour}: {spec} success {_ci(me)} vs best rival {best['spec']} "
                     f"{_ci(best)} (gap {100 * gap:+.0f} pp); failure "
                     f"{_pct(me['failure_rate'])}, c_hat {me['constraint_verdict']}")
    return _worst(*verdicts), "; ".join(parts)


def rule_episode(summary: dict[str, Any], section: dict[str, Any]) -> tuple[str, str]:
    ep = section["episode"]
    outcome = "reaches the goal" if ep["success"] else f"ends in {ep['failure'] or 'timeout'}"
    why = (f"{ep['spec']}, seed {ep['seed']}: {outcome} with {ep['localizations']} "
           f"localizations in {ep['steps']} steps")
    return (CAVEAT if ep["success"] and ep["localizations"] > 0 else FAILS), why


def rule_heatmaps(summary: dict[str, Any], section: dict[str, Any]) -> tuple[str, str]:
    specs = summary["specs"]
    share = {(u["setting"], u["spec"]): u["share_cells_localized"]
             for u in section.get("uniformity", [])}
    settings = sorted({s for s, _ in share})
    wins = [share.get((s, specs["riskrl_paper"]), 0.0) > share.get((s, specs["baserl"]), 0.0)
            for s in settings]
    parts = [f"{s}: {share.get((s, specs['riskrl_paper']), 0):.2f} vs "
             f"{share.get((s, specs['baserl']), 0):.2f}" for s in settings]
    verdict = HOLDS if wins and all(wins) else CAVEAT if any(wins) else FAILS
    return verdict, ("share of visited cells where RiskRL / BaseRL ever localizes: "
                     + "; ".join(parts))


def _series(section: dict[str, Any], spec: str | None = None) -> list[dict[str, Any]]:
    """A sweep's aggregates in the order it ran its levels."""
    return [a for a in section["aggregates"] if spec is None or a["spec"] == spec]


def rule_transition(summary: dict[str, Any], section: dict[str, Any]) -> tuple[str, str]:
    rows = _series(section, summary["specs"]["riskrl_paper"])
    if len(rows) < 2:
        return NOT_RUN, "fewer than two levels ran"
    locs = [a["mean_localizations"] for a in rows]
    rising = locs[-1] > locs[0]
    verdict = _constraint([a["constraint_verdict"] for a in rows])
    if not rising:
        verdict = FAILS
    why = (f"localizations {' -> '.join(f'{x:.1f}' for x in locs)} from the least to the most "
           f"noise; failure {' -> '.join(_pct(a['failure_rate']) for a in rows)}; c_hat "
           f"verdicts {', '.join(a['constraint_verdict'] for a in rows)}")
    return verdict, why


def _common_point(intervals: list[tuple[float, float]]) -> bool:
    return max(lo for lo, _ in intervals) <= min(hi for _, hi in intervals)


def rule_observation(summary: dict[str, Any], section: dict[str, Any]) -> tuple[str, str]:
    rows = _series(section, summary["specs"]["riskrl_paper"])
    if len(rows) < 2:
        return NOT_RUN, "fewer than two levels ran"
    success_flat = _common_point([tuple(a["success_ci95"]) for a in rows])
    loc_ci = [localization_ci95(a) for a in rows]
    locs_flat = _common_point(loc_ci)
    verdict = HOLDS if success_flat and locs_flat else CAVEAT if success_flat else FAILS
    why = (f"success {' -> '.join(_pct(a['success_rate']) for a in rows)} "
           f"({'one common' if success_flat else 'no common'} 95 % interval); localizations "
           f"{' -> '.join(f'{x:.1f}' for x in (a['mean_localizations'] for a in rows))} "
           f"({'one common' if locs_flat else 'no common'} interval)")
    return verdict, why


def rule_risk(summary: dict[str, Any], section: dict[str, Any]) -> tuple[str, str]:
    rows = sorted(section["aggregates"], key=lambda a: a["c_hat"])
    if len(rows) < 2:
        return NOT_RUN, "fewer than two budgets ran"
    trend = (rows[-1]["failure_rate"] >= rows[0]["failure_rate"]
             and rows[-1]["mean_localizations"] < rows[0]["mean_localizations"])
    verdict = _constraint([a["constraint_verdict"] for a in rows])
    if not trend:
        verdict = FAILS
    protocol = ("one policy trained per c_hat" if section.get("per_c_training")
                else "one budget-conditioned policy for every c_hat")
    why = f"{protocol}: " + "; ".join(
        f"c_hat {a['c_hat']:g}: failure {_pct(a['failure_rate'])} ({a['constraint_verdict']}), "
        f"{a['mean_localizations']:.1f} localizations" for a in rows)
    return verdict, why


def rule_mismatch(summary: dict[str, Any], section: dict[str, Any]) -> tuple[str, str]:
    rows = [a for a in section["aggregates"] if "filter=" in a["setting"]]
    if not rows:
        return NOT_RUN, "no mismatched setting ran"
    verdict = _constraint([a["constraint_verdict"] for a in rows])
    worst = max(rows, key=lambda a: a["failure_rate"])
    flagged = [a["setting"] for a in rows if a["ledger_flag"] == "disagree"]
    why = (f"worst mismatched setting {worst['setting']}: failure {_ci(worst, 'failure')} "
           f"({worst['constraint_verdict']}); the ledger disagrees with the measured failure "
           f"on {len(flagged)} of {len(rows)} mismatched settings")
    return verdict, why


def rule_inference(summary: dict[str, Any], section: dict[str, Any]) -> tuple[str, str]:
    specs = summary["specs"]
    rl = {specs["riskrl_paper"], specs["baserl"], *_riskrl_specs(summary)}
    rl_rows = [a for a in section["aggregates"] if a["spec"] in rl]
    if not rl_rows:
        return NOT_RUN, "no RL planner ran"
    worst = max(a["decision_ms_p99"] for a in rl_rows)
    cc = [a for a in summary["sections"].get("ccpomcp", {}).get("aggregates", [])
          if a["spec"].startswith("ccpomcp")]
    cc_text = (f"; CC-POMCP median {max(a['decision_ms_median'] for a in cc):.0f} ms per "
               "decision (paper: about 20 s)" if cc else "")
    verdict = CAVEAT if worst <= RL_DECISION_MS else FAILS
    return verdict, f"RL decisions p99 at most {worst:.2f} ms (paper: <= 20 ms){cc_text}"


def rule_training(summary: dict[str, Any], section: dict[str, Any]) -> tuple[str, str]:
    parts, verdicts = [], []
    for rec in section.get("records", []):
        if "error" in rec:
            parts.append(f"{rec['spec']}: {rec['error']}")
            continue
        algo = rec.get("algo") or rec["spec"].partition(":")[0]
        paper_h = PAPER_TRAINING_H.get(algo)
        hours = rec["wall_s"] / 3600
        parts.append(f"{rec['spec']}: {60 * hours:.0f} min, {rec['env_steps']:,} env steps"
                     + (f" (paper: {paper_h:g} h)" if paper_h else ""))
        verdicts.append(CAVEAT if paper_h is None or hours <= paper_h else FAILS)
    return (_worst(*verdicts) if verdicts else NOT_RUN), "; ".join(parts)


def rule_test_maps(summary: dict[str, Any], section: dict[str, Any]) -> tuple[str, str]:
    mine = _riskrl_specs(summary)
    rows = [a for a in section["aggregates"] if a["spec"] in mine]
    if not rows:
        return NOT_RUN, "no RiskRL cell ran"
    verdict = _constraint([a["constraint_verdict"] for a in rows])
    bad = [f"{a['spec']} on {a['setting']}" for a in rows if a["constraint_verdict"] != "holds"]
    return verdict, (f"{len(rows) - len(bad)} of {len(rows)} RiskRL cells keep c_hat at 95 %"
                     + (f"; not shown to: {', '.join(bad)}" if bad else ""))


def rule_ccpomcp(summary: dict[str, Any], section: dict[str, Any]) -> tuple[str, str]:
    spec = summary["specs"]["riskrl_paper"]
    verdicts, parts = [], []
    for harbour in ("chesapeake", "st_thomas"):
        me = _by(section, harbour, spec)
        cc = next((a for a in section["aggregates"] if a["setting"] == harbour
                   and a["spec"].startswith("ccpomcp")), None)
        if me is None or cc is None:
            return NOT_RUN, f"CC-POMCP or {spec} did not run on {harbour}"
        verdicts.append(gap_verdict(me, cc))
        parts.append(f"{harbour} (n = {cc['episodes']}): {spec} {_ci(me)} vs {cc['spec']} "
                     f"{_ci(cc)}")
    return _worst(*verdicts), "; ".join(parts)


RULES: dict[str, tuple[str, Rule]] = {  # claim key -> (summary section, rule)
    "baselines_train": ("baselines", rule_train),
    "baselines_harbours": ("baselines", rule_harbours),
    "episode": ("episode", rule_episode),
    "heatmaps": ("heatmaps", rule_heatmaps),
    "transition_noise": ("transition_noise", rule_transition),
    "observation_noise": ("observation_noise", rule_observation),
    "risk_sweep": ("risk_sweep", rule_risk),
    "risk_sweep_per_c": ("risk_sweep_per_c", rule_risk),
    "model_mismatch": ("model_mismatch", rule_mismatch),
    "inference": ("baselines", rule_inference),
    "training": ("training", rule_training),
    "test_maps": ("test_maps", rule_test_maps),
    "ccpomcp_harbours": ("ccpomcp", rule_ccpomcp),
}


def judge(claim: Claim, summary: dict[str, Any]) -> tuple[str, str]:
    """The verdict on one claim and the measured figures it rests on."""
    name, rule = RULES[claim.key]
    section = summary["sections"].get(name)
    if section is None:
        if name == "risk_sweep_per_c":
            return OPT_IN, "trains five policies: run with --train-per-c"
        return NOT_RUN, "the experiment was not part of this run"
    if "error" in section:
        return NOT_RUN, section["error"].splitlines()[-1]
    return rule(summary, section)


def _filter(claim: Claim, section: dict[str, Any]) -> list[dict[str, Any]]:
    """The aggregates a claim's table shows (the baselines split by map)."""
    rows = section.get("aggregates", [])
    if claim.key == "baselines_train":
        return [a for a in rows if a["setting"] == "train"]
    if claim.key == "baselines_harbours":
        return [a for a in rows if a["setting"] != "train"]
    return rows


def _images(claim: Claim, section: dict[str, Any], report_dir: Path) -> list[str]:
    files = section.get("images", [])
    if claim.key == "baselines_train":
        files = [f for f in files if "tradeoff" not in f or f.endswith("tradeoff_train.png")]
    elif claim.key == "baselines_harbours":
        files = [f for f in files if "tradeoff_train" not in f]
    elif claim.key == "inference":
        files = []
    return [os.path.relpath(f, report_dir) for f in files]


def render(summary: dict[str, Any], report_dir: Path, draft: bool) -> str:
    """The Markdown text of the report."""
    specs = summary["specs"]
    judged = [(c, *judge(c, summary)) for c in CLAIMS]
    head = ["# Reproducing the RiskRL paper", ""]
    if draft:
        head += ["> **DRAFT** made from a `--" + summary["budget"] + "` run with stand-in "
                 "planners; the figures below do not yet describe the shipped policies. "
                 "Regenerate after shipping (command below).", ""]
    head += [
        "Written by `scripts/reproduce_paper.py` from its summary "
        "(`--report-only` rebuilds this page); edit `uwloc/eval/claims.py` and "
        "`uwloc/eval/report.py`, not this file.", "",
        f"Run: `{summary.get('command') or 'python scripts/reproduce_paper.py'}`, "
        f"{summary['budget']} budget, {summary['particles']} particles, "
        f"{summary['workers']} workers on {summary['cores']} cores, started "
        f"{summary['started']}, {summary['wall_s'] / 60:.1f} min in all, "
        + ("no training." if "risk_sweep_per_c" not in summary["sections"] else
           "no training but the opt-in per-c_hat sweep (its own command below)."), "",
        f"Planners: RiskRL (paper protocol) = `{specs['riskrl_paper']}`; RiskRL "
        f"(budget-aware, one policy for every c_hat) = `{specs['riskrl_budget']}`; BaseRL = "
        f"`{specs['baserl']}`; static policies `m2xl`, `m3xl`; threshold planner `tp:0.02`; "
        "`static:1` (localize before every move) is each map's floor.", "",
        "Verdicts: **holds** (the coded rule passes at 95 %), **holds with a caveat** (passes "
        "in direction but not at 95 %, or the claim cannot be fully judged by data), "
        "**undecided** (against the claim's direction, but too few episodes to contradict it), "
        "**does not hold** (the data contradict it), with the figures the rule used.", "",
        "## Summary", "", "| claim | paper | verdict | ours |", "|---|---|---|---|"]
    for claim, verdict, why in judged:
        anchor = claim.title.lower().replace(" ", "-")
        anchor = "".join(ch for ch in anchor if ch.isalnum() or ch in "-_")
        head.append(f"| [{claim.title}](#{anchor}) | {claim.cite} | **{verdict}** | {why} |")
    body = []
    for claim, verdict, why in judged:
        name = RULES[claim.key][0]
        section = summary["sections"].get(name, {})
        body += ["", f"## {claim.title}", "", f"**Paper** ({claim.cite}): {claim.statement}", "",
                 f"**Verdict: {verdict}.** {why.rstrip('.')}."]
        if claim.caveat:
            body += ["", f"*Caveat:* {claim.caveat}"]
        rows = _filter(claim, section)
        if rows and claim.key != "inference":
            body += ["", markdown_table(rows)]
        for image in _images(claim, section, report_dir):
            body += ["", f"![{claim.title}]({image})"]
        command = (section.get("command") or summary.get("command")
                   or "python scripts/reproduce_paper.py --full")
        if "--only" not in command:
            command += f" --only {name}"
        wall = section.get("wall_s")
        body += ["", f"Command: `{command}`"
                 + (f" ({wall / 60:.1f} min in this run)." if wall is not None else "")]
    body += ["", "## Reading the tables", "", TABLE_NOTE, ""]
    return "\n".join(head + body)


def write_report(summary: dict[str, Any], path: Path, draft: bool) -> Path:
    atomic_write_text(path, render(summary, path.parent, draft))
    return path
