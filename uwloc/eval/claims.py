"""The paper's statements that ``docs/reproduction.md`` checks, one per figure or claim.

Transcribed from ``shared/reference/riskrl-paper.tex`` (sections as numbered in the paper;
figure numbers follow the order of its captions). The paper has no results table and its
figures are empty in the source, so the only numbers are those in its text. ``caveat`` is the
hand-written part of a verdict: what a coded rule cannot know (an unstated protocol, a
choice this reproduction had to make).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Claim:
    key: str  # the experiment of the summary it is judged on
    title: str
    cite: str  # section and figure of the paper
    statement: str  # quoted or closely paraphrased, with its numbers
    caveat: str = ""


CLAIMS: tuple[Claim, ...] = (
    Claim("baselines_train", "Baselines on `train`", "Sec. V-C, Figs. 6-7",
          '"we set c=0.4 for general training, and the policy successfully achieves this '
          'threshold"; on `train` RiskRL "had similar success rates to (M2xL) and (M3xL)"; '
          "BaseRL performs like CC-POMCP with a slightly higher success rate. No numbers.",
          "The paper gives no numbers for `train`; our threshold planner's threshold (0.02) is "
          "our choice (the paper never states its value)."),
    Claim("baselines_harbours", "Baselines on the harbours (zero-shot transfer)",
          "Sec. V-C, Fig. 7; Abstract; Sec. I",
          "RiskRL success **57 %** on `chesapeake` and **61 %** on `st_thomas`; the next best "
          "planner **31 %** (19.7 localizations) and **29 %** (22.4 localizations); "
          '"at least a 26 % increase in success rates" in unseen environments; BaseRL '
          "averages **4.8** and **2.6** localizations with success on par with M2xL.",
          "Our harbours are continuous re-implementations of the paper's grids and our "
          "heuristics are strong there (static policies rarely fail on wide water), so the "
          "gap the paper measured against them need not carry over."),
    Claim("episode", "Qualitative episode", "Sec. V-B, Fig. 5",
          'The robot "consistently localizes in the Start Area and Middle Tunnel", more often '
          "inside the tunnel, less in the open after it, and near the goal (c = 0.4).",
          "Qualitative: read the picture; the coded rule only checks that the episode reaches "
          "the goal with some localizations. The heatmaps below are the quantitative form."),
    Claim("heatmaps", "Localization heatmaps", "Sec. V-D, Fig. 8",
          "250 runs on a predefined path per map: BaseRL localizes near obstacles and turns; "
          'RiskRL "distributes localizations more uniformly along the path".',
          "Uniformity is measured as the share of visited cells where the planner ever "
          "localizes; the paper does not say how it judged it."),
    Claim("transition_noise", "Transition noise", "Sec. V-E, Fig. 9",
          '"the localization count increases as the transition noise increases" and "RiskRL '
          'respects the constraint even at the highest transition noise" (c = 0.4, `train`).',
          "The paper gives neither the levels nor whether the filter follows the true noise; "
          "we sweep the forward probability 0.9 to 0.5 with a matched filter."),
    Claim("observation_noise", "Observation noise", "Sec. V-E, Fig. 10",
          '"observation noise does not impact the agent\'s performance": success and '
          "localizations stay consistent across levels.",
          "Levels not given in the paper; we sweep the true-cell probability of a fix 1.0 to "
          "0.4 (remaining mass on the 8 neighbours), filter matched."),
    Claim("risk_sweep", "Risk sweep", "Sec. V-F, Fig. 11",
          '"As c increases, the agent becomes more risk-averse, resulting in a higher '
          'frequency of localization and fewer failures."',
          "The paper's c here behaves as a survival threshold, elsewhere as the allowed "
          "failure; we sweep the failure budget c_hat (higher = riskier), so the expected "
          "direction is reversed: more failures and fewer localizations as c_hat grows. One "
          "budget-conditioned policy serves every c_hat (the paper trained one per value)."),
    Claim("risk_sweep_per_c", "Risk sweep, one policy per c_hat (the paper's protocol)",
          "Sec. V-F, Fig. 11",
          "The same sweep as the paper ran it: a policy trained for each c (paper preset: "
          "inputs p_hat, d_hat and the previous action, `train` only, one c_hat each).",
          "Opt-in (`--train-per-c`, five trainings); each policy trained for the minutes given "
          "in the command, far less than the paper's hours, so this shows the protocol, not "
          "its best. Evaluated on fresh `train` seeds, judged against its own c_hat."),
    Claim("model_mismatch", "Model mismatch", "Sec. I (L67), Sec. II-A",
          "RiskRL reduces \"the need for accurate transition and observation models\" (no "
          "dedicated experiment in the paper).",
          "Our own protocol: the world's noise changes while the filter keeps 80/10/10 motion "
          "and exact fixes; the ledger shows where the filter's predicted failure goes wrong."),
    Claim("inference", "Inference time", "Sec. V-C (L243), Sec. I",
          'CC-POMCP "takes around **20 seconds** to choose one action, while BaseRL and RiskRL '
          'only take a maximum of **20 milliseconds**".',
          "Our CC-POMCP is a different implementation (numpy, 1,000 simulations by default) on "
          "other hardware (CPU); only the RL bound is directly comparable."),
    Claim("training", "Training time", "Sec. V-A (L221)",
          '"allotting **8 hours** for BaseRL and **12 hours** for RiskRL to reach ~200 '
          'episodes" on one 2080 Ti.',
          "Read from the shipped policies' own training curves (no training is run here); our "
          "policies train on CPU cores."),
    Claim("test_maps", "Beyond the paper: five generated test maps", "(not in the paper)",
          "The same baselines on `gen:2000`-`gen:2004`, test seeds nothing trains or selects "
          "on: does RiskRL keep c_hat = 0.4 on worlds it has never seen?"),
    Claim("ccpomcp_harbours", "Beyond the paper: CC-POMCP on the harbours",
          "Sec. I (L69) claims it, Sec. V does not report it",
          'RiskRL "outperforms the BaseRL and CC-POMCP baselines by at least 26 %" in '
          "unseen environments.",
          "Few episodes (CC-POMCP is the slowest planner); the intervals say how little that "
          "decides."),
)
