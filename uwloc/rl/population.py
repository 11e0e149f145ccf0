"""Several seeds of one run in parallel processes, and the member whose choice scores best.

On two cores the learner (one torch thread) leaves one idle; a second seed uses it. Each
member is a whole ``uwloc train`` run in ``OUT/seedK`` (its command line comes from the caller,
which knows the CLI: ``uwloc.rl`` does not). When all have finished, each member's selected
policy is judged by the selection's own :class:`~uwloc.rl.selection.Rule` on the held-out
episodes its final selection played (the same seeds for every member), and the best member's
files are copied to ``OUT``. Members trained at prices carry instead the score of their
calibrated use (``calibrated.json``, written after training by the command line:
:mod:`uwloc.planners.calibrated_score`), and rank by it where all have one: their own rule,
which prices their failures at the training prices, ranked eight priced runs nearly against
their validation. Also here: :func:`export_policy`, how a run's choice becomes a shipped policy
folder.
"""

from __future__ import annotations

import json
import subprocess
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from uwloc.atomic import atomic_write_bytes, atomic_write_text
from uwloc.errors import UwlocError
from uwloc.rl.checkpoint import file_digest, load_policy
from uwloc.rl.selection import Candidate, rule, write_rows

MEMBER_PREFIX = "seed"
CALIBRATED = "calibrated.json"  # a priced run's calibrated score: unreached cells, ratio
RUN_CHOICE = ("best.pt", "config.json", "evals.csv", "selection.csv", CALIBRATED)  # copied
EXPORTED = ("config.json", "evals.csv", "selection.csv", "population.csv",
            CALIBRATED)  # beside policy.pt


@dataclass(frozen=True)
class Member:
    seed: int
    run_dir: Path
    choice: Candidate  # its selected policy as its final selection scored it (no actor)
    calibrated: dict[str, Any] | None = None  # its calibrated score (priced runs), if any

    def calibrated_key(self) -> tuple[int, float]:
        assert self.calibrated is not None
        return int(self.calibrated["unreached"]), float(self.calibrated["ratio"])


def member_dirs(out: Path, seeds: Sequence[int] | None) -> dict[int, Path]:
    """Member directories by seed: ``seeds`` for a new population (``out`` must be empty),
    or ``None`` for the members already in ``out`` (a resumed one)."""
    if seeds is None:
        found = sorted(int(d.name[len(MEMBER_PREFIX):]) for d in out.glob(f"{MEMBER_PREFIX}*")
                       if d.is_dir() and d.name[len(MEMBER_PREFIX):].isdigit())
        if not found:
            raise UwlocError(f"--resume: no members ({MEMBER_PREFIX}*/) in {out}")
        seeds = found
    elif out.exists() and any(out.iterdir()):
        raise UwlocError(f"{out} is not empty; choose another --out or pass --resume")
    return {s: out / f"{MEMBER_PREFIX}{s}" for s in seeds}


def run_members(commands: Sequence[Sequence[str]]) -> list[int]:
    """Start every command at once and wait for all; Ctrl-C reaches the members too (one
    process group), so they save and stop while this keeps waiting. Their exit codes."""
    procs = [subprocess.Popen(list(cmd)) for cmd in commands]
    codes = []
    for proc in procs:
        while True:
            try:
                codes.append(proc.wait())
                break
            except KeyboardInterrupt:
                continue
    return codes


def train_population(out: Path, seeds: Sequence[int] | None,
                     command: Callable[[int, Path], Sequence[str]]) -> tuple[Member, list[int]]:
    """Train the members (``command(seed, dir)`` runs one), choose among them, copy the
    chosen member's files to ``out`` and write ``population.csv``; the choice and the exit
    codes (130 where a member was interrupted)."""
    dirs = member_dirs(out, seeds)
    print(f"training {len(dirs)} members in parallel: {', '.join(map(str, dirs.values()))} "
          f"(progress in each member's episodes.csv)")
    codes = run_members([command(s, d) for s, d in dirs.items()])
    if any(c not in (0, 130) for c in codes):
        raise UwlocError(f"a member failed (exit codes {codes}); see its directory in {out}")
    members = [member(s, d) for s, d in dirs.items()]
    chosen = choose_member(members)
    for name in RUN_CHOICE:
        if (chosen.run_dir / name).is_file():
            atomic_write_bytes(out / name, (chosen.run_dir / name).read_bytes())
        else:
            (out / name).unlink(missing_ok=True)  # left from an earlier choice
    write_rows(out / "population.csv", [
        {"seed": m.seed, "episodes": m.choice.episodes, "failure_rate": m.choice.failure_rate,
         "timeout_rate": m.choice.timeout_rate, "localizations": m.choice.localizations,
         **({} if m.calibrated is None else {
             "calibrated_unreached": m.calibrated["unreached"],
             "calibrated_ratio": m.calibrated["ratio"]}),
         "chosen": m is chosen} for m in members])
    return chosen, codes


def member(seed: int, run_dir: Path) -> Member:
    _, _, meta = load_policy(run_dir / "best.pt")
    return Member(seed, run_dir, Candidate.from_summary(meta["eval"]),
                  member_calibrated(run_dir))


def member_calibrated(run_dir: Path) -> dict[str, Any] | None:
    """The run's calibrated score record, if it scored the run's ``best.pt``."""
    path = run_dir / CALIBRATED
    calibrated = json.loads(path.read_text()) if path.is_file() else None
    if calibrated is not None and calibrated.get("policy") != file_digest(run_dir / "best.pt"):
        return None  # scored another policy (the run was resumed and chose again since)
    return calibrated


def calibrated_record(policy: Path, summary: dict[str, Any]) -> dict[str, Any]:
    """What ``calibrated.json`` holds: a calibrated score's ``summary`` and the digest of
    the policy file it scored (a record of another policy is ignored)."""
    return {**summary, "policy": file_digest(policy)}


def choose_member(members: Sequence[Member]) -> Member:
    """The member ranking first by calibrated score (fewest unreached cells, then the lowest
    localization ratio) where every member has one, else by the members' own final rule."""
    if all(m.calibrated is not None for m in members):
        return min(members, key=Member.calibrated_key)
    _, config, _ = load_policy(members[0].run_dir / "best.pt")
    final = rule(config.constraint, config.selection, config.selection.margin,
                 float(config.env.get("reward_fail", 0.0)))
    best = final.ranked([m.choice for m in members])[0]
    return next(m for m in members if m.choice is best)


def export_policy(run_dir: Path, dest: Path) -> Path:
    """Copy ``best.pt`` (as ``policy.pt``), ``config.json``, ``evals.csv`` (the training
    curve), ``selection.csv``, ``population.csv`` and the selected evaluation
    (``selection.json``) to ``dest``: what ``make_planner("riskrl")`` loads."""
    best = run_dir / "best.pt"
    if not best.is_file():
        raise UwlocError(f"{best}: no best policy to export")
    _, _, meta = load_policy(best)  # refuse to export what cannot be loaded
    atomic_write_bytes(dest / "policy.pt", best.read_bytes())
    for name in EXPORTED:
        if (run_dir / name).is_file():
            atomic_write_bytes(dest / name, (run_dir / name).read_bytes())
        else:
            (dest / name).unlink(missing_ok=True)  # left from an earlier export
    atomic_write_text(dest / "selection.json", json.dumps(meta, indent=2) + "\n")
    return dest / "policy.pt"
