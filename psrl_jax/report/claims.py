"""The paper's claims, env by env and section (its Results section and Table 1), and the project's own
targets beside them, as checks on our numbers (verdicts.py computes them)."""

from __future__ import annotations

from typing import NamedTuple

from psrl_jax.config import DEFAULT_ALGO
from psrl_jax.experiment import FRACS, KS, asym_label
from psrl_jax.report.table1 import PAPER_TABLE1

SOLVED = {"acrobot": -100.0, "cartpole": 475.0}  # Gym's reward thresholds of Acrobot-v1 and CartPole-v1
# (low, high) of an env's returns: a uniformly random policy's mean return (1,000 episodes of this
# project's envs) and the largest return an episode can have. Claims of equality allow a tenth of it.
RETURN_RANGE = {"acrobot": (-499.0, 0.0), "cartpole": (22.8, 500.0), "mountaincar": (-200.0, 0.0),
                "pendulum": (-1238.0, 0.0), "cartpole-continuous": (28.7, 500.0), "reacher": (-42.9, 0.0)}
EQUIVALENCE_MARGIN = 0.1  # of the return range


def margin(env: str) -> float:
    """How far apart two returns of `env` may be for a claim of equality to hold."""
    low, high = RETURN_RANGE[env]
    return EQUIVALENCE_MARGIN * (high - low)


class Claim(NamedTuple):
    text: str  # the paper's words
    checks: list  # (relation, a, b): relation of method labels (or a number) that the claim needs
    any_of: bool = False  # one check suffices (else all must hold)
    target: bool = False  # the project's own target, not a claim of the paper


def paper_claims(env: str, algo: str) -> dict[str, list[Claim]]:
    """The paper's claims about `env` (its Results section and Table 1), by report section."""
    asym = asym_label(algo)
    e2es = [("better", "PSRL-0", "E2E"), ("better", "PSRL-0", "E2E-(0+n)")]
    no_gain_k = [("not_better", f"PSRL-{k}", "PSRL-0") for k in KS[1:]]
    pre = {m: [f"{m} {100 * f:g}%" for f in FRACS] for m in ("repr-first", "policy-first")}
    beats_repr_first, beats_policy_first = ([("better", "PSRL-0", p) for p in pre[m]]
                                            for m in ("repr-first", "policy-first"))
    main = {
        "acrobot": [
            Claim("PSRL is essentially as effective as learning in its fully observable counterpart",
                  [("not_better", "true-state", "PSRL-0")]),
            Claim("both variants of end-to-end learning [learn] considerably slower", e2es),
            Claim(f"{asym} significantly outperforms E2E approaches",
                  [("better", asym, "E2E"), ("better", asym, "E2E-(0+n)")]),
            Claim("but remains clearly below PSRL", [("better", "PSRL-0", asym)]),
            Claim("there appears to be little advantage to PSRL-K for K>0", no_gain_k),
            Claim("PSRL-0 solves Acrobot-v1 (Gym's threshold, mean final return >= -100)",
                  [("solves", "PSRL-0", SOLVED["acrobot"])], target=True)],
        "cartpole": [
            Claim("PSRL again exhibits a clear advantage over end-to-end approaches as well as asymmetric DQN",
                  [*e2es, ("better", "PSRL-0", asym)]),
            Claim("in this domain there is a clear advantage in the knowledge of true state",
                  [("better", "true-state", "PSRL-0")]),
            Claim("there appears to be little advantage to PSRL-K for K>0", no_gain_k),
            Claim("PSRL-0 solves CartPole-v1 (Gym's threshold, mean final return >= 475)",
                  [("solves", "PSRL-0", SOLVED["cartpole"])], target=True)],
        "mountaincar": [
            Claim("end-to-end performs extremely well, essentially no different from using the true state",
                  [("comparable", "E2E", "true-state")]),
            Claim("PSRL-0 is tangibly worse", [("better", "E2E", "PSRL-0")]),
            Claim("but in this case PSRL-2 performs better", [("better", "PSRL-2", "PSRL-0")])],
        "pendulum": [
            Claim("both asymmetric actor-critic and PSRL outperform end-to-end approaches by a large margin",
                  [("better", asym, "E2E"), ("better", asym, "E2E-(0+n)"), *e2es]),
            Claim("although [they] learn tangibly slower than true-state PPO",
                  [("better", "true-state", "PSRL-0"), ("better", "true-state", asym)]),
            Claim("PSRL-0 learns somewhat faster than asymmetric actor-critic", [("better", "PSRL-0", asym)]),
            Claim("PSRL-0 performance is comparable to PSRL-K for several values of K", no_gain_k)],
        "cartpole-continuous": [
            Claim("asymmetric actor critic no longer outperforms one of the end-to-end baselines",
                  [("not_better", asym, "E2E"), ("not_better", asym, "E2E-(0+n)")], any_of=True),
            Claim("PSRL, however, maintains an advantage over both", e2es),
            Claim("PSRL-0 performance is comparable to PSRL-K for several values of K", no_gain_k)],
        "reacher": [
            Claim("PSRL and APPO are both comparable", [("comparable", "PSRL-0", asym)]),
            Claim("and actually learn somewhat faster than the approach which knows the true state",
                  [("better", "PSRL-0", "true-state"), ("better", asym, "true-state")]),
            Claim("whereas end-to-end approaches are considerably worse", e2es)],
    }[env]
    if DEFAULT_ALGO[env] == "ddqn":  # the paper's setting of the env, whatever algo ran
        ablations = [Claim("the joint representation and policy training in PSRL appears uniformly more "
                           "advantageous than [representation first] in the DQN setting", beats_repr_first),
                     Claim("... and than [policy first]", beats_policy_first)]
    else:
        ablations = [{
            "pendulum": Claim("neither the representation first nor the policy first baselines are as effective "
                              "as PSRL in the majority of cases (Pendulum is not among the exceptions)",
                              beats_repr_first),
            "cartpole-continuous": Claim("representation first is effective in Continuous Cart Pole ..., actually "
                                         "outperforming [PSRL] under one configuration",
                                         [("better", p, "PSRL-0") for p in pre["repr-first"]], any_of=True),
            "reacher": Claim("representation first is ... indistinguishable from PSRL in [Reacher]",
                             [("comparable", p, "PSRL-0") for p in pre["repr-first"]]),
        }[env], Claim("the policy first baseline is nearly always poor", beats_policy_first)]
    paper_mse = PAPER_TABLE1[env][0][0]
    interpretability = [
        Claim("while PSRL yields highly accurate state predictions, latent embedding in E2E is entirely "
              "uninterpretable, with distance to true state often many orders of magnitude higher",
              [("lower_mse", "psrl0", "e2e_raw")]),
        Claim(f"Table 1: PSRL-0 test MSE {paper_mse:g} (ours at or below it)",
              [("at_most", "psrl0", paper_mse)], target=True),
        Claim("(not the paper's: a linear probe is the fair comparison) PSRL-0's g is at least 10 times closer to s "
              "than a linear probe of the E2E-(0+n) embedding", [("tenfold_lower_mse", "psrl0", "e2e_probe")],
              target=True),
        Claim("(not the paper's) ... and so when the probe is fitted and scored on PSRL-0's episodes",
              [("tenfold_lower_mse", "psrl0", "e2e_probe_on_psrl0")], target=True)]
    return {"results": main, "ablations": ablations, "interpretability": interpretability}
