"""What a trained agent's policy does, in terms of the state (psrl_jax.explain's library).

    result = explain_run("runs/cartpole", agents=[0], episodes=32, depth=3)   # writes RUN/explain/

Each agent rolls out `episodes` episodes of its evaluation policy, recording what its head pi~
reads at every step, x (policy_head: g(o) in the units of s, then h; s for true-state; the CNN's
features for e2e, adqn and appo), and the action it takes. From them, per agent:
- sensitivity: per input, mean |d score / d x_i| x the spread of x_i (sensitivity.py);
- policy maps: the head's decision over a plane of two state dimensions, the other inputs held at
  the visited median (latents at their mean), the visited states over it (policy_map.py);
- distilled trees of depth 1 to 8 (and `depth`), fitted from g(o) (s; the features) to the actions
  on the first half of the episodes, scored on the second, then run in the env as the policy on
  g(o) from pixels, from the agent's starting states (distillation.py).
Methods whose head reads no state (e2e, adqn, appo) get the trees alone, on their features.
Written to OUT (default RUN/explain/): explain.json, explain.md and, per agent, agent-NNN/
policy-map-<a>-<b>.png (and .npz: its grid and decisions), sensitivity.png, rules.txt and tree.json.
"""

from __future__ import annotations

import functools
import re
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from psrl_jax.agents import point_label
from psrl_jax.config import Config, ConfigError
from psrl_jax.decision_tree import Tree, stack_trees, tree_json, tree_rules
from psrl_jax.distillation import distil, make_tree_rollout, make_tree_visits, tree_nodes
from psrl_jax.files import read_json
from psrl_jax.evaluate import make_trace
from psrl_jax.methods import METHODS
from psrl_jax.policy import Policy, load_policies
from psrl_jax.policy_head import HeadInput, head_input, is_discrete, make_decide, make_reader
from psrl_jax.policy_map import draw_continuous_map, draw_discrete_map, hold_point, plane
from psrl_jax.programs import compiler_options
from psrl_jax.run_folder import RunFolder, unfinished, write_json, write_text
from psrl_jax.sensitivity import draw_sensitivity, sensitivity
from psrl_jax.trainers import make_trainer

EXPLAIN_DIR = "explain"  # RUN/explain/: what explain_run writes by default
EXPLAIN_FILE = "explain.json"
DEPTH_SCAN = 8  # trees of every depth up to this one are fitted and run
WITHIN = 0.1  # a tree is "within 10%" of the agent where its return is at least the agent's - 10% of |agent's|
ACTION_NAMES = {"cartpole": ("push left", "push right"), "acrobot": ("torque -1", "torque 0", "torque +1"),
                "mountaincar": ("push left", "no push", "push right"), "pendulum": ("torque",),
                "cartpole-continuous": ("force",), "reacher": ("torque 1", "torque 2")}
STATE_UNITS = {"cartpole": ("m", "m/s", "rad", "rad/s"), "cartpole-continuous": ("m", "m/s", "rad", "rad/s"),
               "acrobot": ("", "", "", "", "rad/s", "rad/s"), "mountaincar": ("m", ""), "pendulum": ("", "", "rad/s"),
               "reacher": ("",) * 6 + ("rad/s", "rad/s") + ("",) * 3}


def explain_dir(run_dir: str | Path) -> Path:
    return Path(run_dir) / EXPLAIN_DIR


def read_explanation(run_dir: str | Path) -> dict | None:
    """The explain.json that explain_run wrote into RUN/explain/, or None; errors.BrokenFile, in one
    line, for one cut short or not a mapping (files.read_json)."""
    path = explain_dir(run_dir) / EXPLAIN_FILE
    return read_json(path, {"agents": list}, f"delete {path.parent} and explain the run again") if path.is_file() else None


def within(tree_return: float, agent_return: float) -> bool:
    """Whether a tree's return is within WITHIN of the agent's (or above it)."""
    return tree_return >= agent_return - WITHIN * abs(agent_return)


def smallest_within(depths: list[int], tree_returns: list[float], agent_return: float) -> int | None:
    """The smallest depth whose tree's return is within WITHIN of the agent's; None if none is."""
    return next((d for d, r in zip(depths, tree_returns) if within(r, agent_return)), None)


def action_names(config: Config) -> list[str]:
    space = config.make_env(pixels=False).action_space()
    count = space.n if hasattr(space, "n") else space.shape[0]
    names = ACTION_NAMES.get(config.env, ())
    return list(names) if len(names) == count else [f"action {i}" for i in range(count)]


def input_units(config: Config, head: HeadInput) -> list[str]:
    """The unit of each input ('' where none is known, or the inputs are not the state's)."""
    units = STATE_UNITS.get(config.env, ()) if head.named else ()
    return [units[i] if i < min(len(units), head.state) else "" for i in range(len(head.names))]


def labelled(name: str, unit: str) -> str:
    return f"{name} ({unit})" if unit else name


def _slug(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_]+", "-", name).strip("-")


def policy_head_input(policy: Policy) -> HeadInput:
    return head_input(policy.config, int(policy.hparams.k), float(policy.hparams.beta), policy.reads_true_state())


def parse_dims(text: str | None, config: Config) -> tuple[str, str] | None:
    """--dims 'a,b' -> (a, b), two different names of the state's dimensions; ConfigError otherwise."""
    if text is None:
        return None
    names = list(config.make_env(pixels=False).state_names)
    dims = [d.strip() for d in text.split(",")]
    if len(dims) != 2 or dims[0] == dims[1]:
        raise ConfigError(f"--dims takes two different dimensions of the state, as a,b; got {text!r}")
    unknown = [d for d in dims if d not in names]
    if unknown:
        raise ConfigError(f"--dims: unknown dimension {unknown[0]!r} of {config.env}; valid: {', '.join(names)}")
    if not METHODS[config.method].bottleneck and METHODS[config.method].pixels:
        raise ConfigError(f"--dims: {config.method} agents read the CNN's features, not g(o) or s: there is no plane "
                          "of the state to map; methods with one: "
                          + ", ".join(m for m, v in METHODS.items() if v.bottleneck or not v.pixels))
    return dims[0], dims[1]


def make_collect(config: Config, episodes: int):
    """Build collect(params, hparams, env_steps, key) -> {"x": f32[T, E, m] (the head's inputs),
    "action": [T, E, ...], "alive": f32[T, E], "reward": f32[T, E], "s": f32[T, E, n]}: `episodes`
    episodes of the agent's evaluation policy at env_steps, stepped as the evaluation steps them."""
    env = config.make_env(METHODS[config.method].pixels)
    policy = make_trainer(config).policy
    read = make_reader(config)
    trace = make_trace(env, episodes, lambda step: {"x": step.pred, "action": step.action, "alive": step.alive,
                                                    "reward": step.reward, "s": step.s})

    def collect(params, hparams, env_steps, key):
        own = policy(params, hparams, env_steps)
        return trace(lambda obs, s: (own(obs, s)[0], read(params, hparams, env_steps, obs, s)), key)

    return collect


class Explainer:
    """The jitted programs of one run's explanation, compiled once for all its agents."""

    def __init__(self, config: Config, episodes: int, depth_max: int):
        options = compiler_options(config)
        decide = make_decide(config)
        self.collect = jax.jit(make_collect(config, episodes), compiler_options=options)
        self.decide = jax.jit(decide, compiler_options=options)

        def analyse(params, hparams, env_steps, x, mask):  # the sensitivity, and the head's actions at x
            out = sensitivity(lambda xb: decide(params, hparams, env_steps, xb).score, x, mask)
            return {**out, "action": decide(params, hparams, env_steps, x).action}

        self.analyse = jax.jit(analyse, compiler_options=options)
        trees = jax.vmap(make_tree_rollout(config, episodes, depth_max), in_axes=(None, None, None, 0, None))
        self.trees = jax.jit(trees, compiler_options=options)  # a stack of trees, side by side
        visits = jax.vmap(make_tree_visits(config, episodes, depth_max), in_axes=(None, None, None, 0, None))
        self.visits = jax.jit(visits, compiler_options=options)  # the states each tree meets (DAgger)


@functools.lru_cache(maxsize=4)
def explainer_for(config: Config, episodes: int, depth_max: int) -> Explainer:
    """The Explainer of a config, made once per process: explaining another run of it traces nothing again."""
    return Explainer(config, episodes, depth_max)


def _tree(trees: Tree, i: int) -> Tree:
    return Tree(*(np.asarray(a)[i] for a in trees))


def default_planes(sens: np.ndarray, head: HeadInput) -> list[tuple[int, int]]:
    """The two pairs of state dimensions the policy is most sensitive to: (1st, 2nd), (1st, 3rd)."""
    top = [int(i) for i in np.argsort(-sens[: head.state], kind="stable")]
    return [(top[0], top[1])] if len(top) == 2 else [(top[0], top[1]), (top[0], top[2])]


def _describe(config: Config):
    names = action_names(config)
    if is_discrete(config):
        return lambda v: names[int(v)]
    return lambda v: ", ".join(f"{n} {float(a):+.3g}" for n, a in zip(names, np.atleast_1d(v)))


class Episodes(NamedTuple):
    """One agent's collected episodes, on the host: T steps (the env's episode length) of E episodes."""

    x: np.ndarray  # f32[T, E, m]: the head's inputs
    action: np.ndarray  # [T, E] (discrete) or f32[T, E, A]
    alive: np.ndarray  # bool[T, E]: the steps of the episodes
    s: np.ndarray  # f32[T, E, n]
    returns: np.ndarray  # f32[E]

    def visited(self) -> tuple[np.ndarray, np.ndarray]:
        """The inputs of every step as rows, f32[T * E, m], and which of them the episodes ran, f32[T * E]."""
        return self.x.reshape(-1, self.x.shape[-1]), self.alive.reshape(-1).astype(np.float32)


def collect_episodes(policy: Policy, explainer: Explainer, key) -> Episodes:
    data = jax.device_get(explainer.collect(policy.params, policy.hparams, policy.env_steps, key))
    alive = np.asarray(data["alive"]) > 0
    return Episodes(np.asarray(data["x"]), np.asarray(data["action"]), alive, np.asarray(data["s"]),
                    (alive * np.asarray(data["reward"])).sum(0))


def _score_name(config: Config) -> str:
    return "Q margin" if config.algo == "ddqn" else ("logit margin" if is_discrete(config) else "mean action")


def read_and_map(policy: Policy, head: HeadInput, explainer: Explainer, ep: Episodes, dims, folder: Path,
                 title: str) -> tuple[dict, list[Path]]:
    """The sensitivity and the policy maps of an agent whose head reads the state (head.state > 0): ->
    (its row's "sensitivity", "read_most", "head_matches" and "maps"; the files written)."""
    config, n = policy.config, head.state
    args = (policy.params, policy.hparams, policy.env_steps)
    units, discrete, score_name = input_units(config, head), is_discrete(config), _score_name(config)
    flat, mask = ep.visited()
    found = jax.device_get(explainer.analyse(*args, flat, mask))
    sens = np.where(head.active, np.asarray(found["sensitivity"], np.float64), 0.0)
    done, taken = np.asarray(found["action"])[mask > 0], ep.action.reshape(len(mask), *ep.action.shape[2:])[mask > 0]
    matches = done == taken if discrete else np.all(np.isclose(done, taken, atol=1e-5), -1)
    shown = np.flatnonzero(head.active)
    row = {"sensitivity": {head.names[i]: float(sens[i]) for i in shown},
           "read_most": [head.names[i] for i in sorted(range(n), key=lambda i: -sens[i])],
           "head_matches": float(np.mean(matches)), "maps": []}
    files = [draw_sensitivity(sens[shown], [labelled(head.names[i], units[i]) for i in shown], shown < n,
                              folder / "sensitivity.png", f"{title}: what the policy reads", score_name)]
    # by place: an unsupervised bottleneck's z_j stands where s_j does
    index = {name: i for i, name in enumerate(config.make_env(pixels=False).state_names)}
    planes = [(index[dims[0]], index[dims[1]])] if dims else default_planes(sens, head)
    hold = hold_point(flat, mask, np.arange(flat.shape[1]) >= n)
    grids = [plane(flat, mask, a, b, hold) for a, b in planes]
    decided = jax.device_get(explainer.decide(*args, jnp.asarray(np.concatenate([g[2] for g in grids]))))
    size = len(grids[0][0])
    seen = "g(o)" if head.reads != "s" else "s"
    for p, ((a, b), (u, v, _)) in enumerate(zip(planes, grids)):
        part = slice(p * size * size, (p + 1) * size * size)
        action, score = (np.asarray(d)[part].reshape(size, size, *np.shape(d)[1:]) for d in decided)
        path = folder / f"policy-map-{_slug(head.names[a])}-{_slug(head.names[b])}.png"
        axes = (labelled(head.names[a], units[a]), labelled(head.names[b], units[b]))
        visited = flat[mask > 0][:, [a, b]]
        if discrete:
            draw_discrete_map(u, v, action, score, visited, axes, action_names(config), score_name, seen, path, title)
        else:
            draw_continuous_map(u, v, action, visited, axes, action_names(config), seen, path, title)
        np.savez_compressed(path.with_suffix(".npz"), u=u, v=v, action=action, score=score, hold=hold,
                            dims=np.array([head.names[a], head.names[b]]))
        row["maps"].append({"dims": [head.names[a], head.names[b]], "file": str(path),
                            "data": str(path.with_suffix(".npz"))})
        files += [path, path.with_suffix(".npz")]
    return row, files


def dagger_data(policy: Policy, explainer: Explainer, data: list[tuple], trees: Tree, key, discrete: bool) -> list[tuple]:
    """One round of DAgger with VIPER's weights: each tree of the stack acts in the env, the agent labels
    the inputs it met with its own decisions (weighted by its Q or logit margin where actions are discrete:
    states where the choice matters count more), and they join that tree's data (x, y, weight)."""
    args = (policy.params, policy.hparams, policy.env_steps)
    seen = jax.device_get(explainer.visits(*args, jax.tree.map(jnp.asarray, trees), key))
    x, alive = np.asarray(seen["x"]), np.asarray(seen["alive"]) > 0
    decided = jax.device_get(explainer.decide(*args, jnp.asarray(x.reshape(-1, x.shape[-1]))))
    action, score = (np.asarray(v).reshape(*alive.shape, *np.shape(v)[1:]) for v in (decided.action, decided.score))
    grown = []
    for d, (xd, yd, wd) in enumerate(data):
        keep = alive[d]
        yn = action[d][keep] if discrete else action[d][keep].reshape(int(keep.sum()), -1)
        wn = np.abs(score[d][keep]) if discrete else None
        grown.append((np.concatenate([xd, x[d][keep]]), np.concatenate([yd, yn]),
                      None if wn is None else np.concatenate([wd, wn])))
    return grown


def dagger_rounds(policy: Policy, explainer: Explainer, ep: Episodes, fitted: tuple, first: tuple, rest: tuple,
                  rounds: int, key) -> tuple[list, Tree, list[float]]:
    """VIPER: `rounds` rounds of dagger_data from the trees `first` (distil's, on the agent's steps `fitted`
    alone), the agent's steps weighted by its margins too; per depth, the tree of the round (the first one
    included) whose return is best on episodes of their own (keys beside the explanation's) ->
    (models, trees, fidelities) as distil gives them. rest: distil's arguments after its data."""
    x_fit, y_fit = fitted
    _, _, _, depths, discrete, _ = rest
    weight = None
    if discrete:  # the agent's margins on its own steps, every step at once: one shape for every agent
        score = jax.device_get(explainer.decide(policy.params, policy.hparams, policy.env_steps,
                                                jnp.asarray(ep.visited()[0])).score)
        half = ep.alive.shape[1] // 2
        weight = np.abs(np.asarray(score).reshape(ep.alive.shape)[:, :half][ep.alive[:, :half]])
    data = [(x_fit, y_fit, weight)] * len(depths)
    rounds_made = [first]
    for r in range(rounds):
        data = dagger_data(policy, explainer, data, rounds_made[-1][1], jax.random.fold_in(key, r + 1), discrete)
        rounds_made.append(distil(data, *rest))
    args, held_out = (policy.params, policy.hparams, policy.env_steps), jax.random.fold_in(key, 1000)
    returns = [np.asarray(jax.device_get(explainer.trees(*args, jax.tree.map(jnp.asarray, t), held_out))).mean(-1)
               for _, t, _ in rounds_made]  # per round, f32[D]
    best = np.argmax(np.stack(returns), 0)  # the first round wins ties
    pick = [rounds_made[b] for b in best]
    trees = stack_trees([_tree(t, d) for d, (_, t, _) in enumerate(pick)])
    return [m[d] for d, (m, _, _) in enumerate(pick)], trees, [f[d] for d, (_, _, f) in enumerate(pick)]


def distil_policy(policy: Policy, head: HeadInput, explainer: Explainer, ep: Episodes, depth: int, key,
                  folder: Path, title: str, dagger: int = 0) -> tuple[dict, list[Path]]:
    """Trees of depth 1 to max(DEPTH_SCAN, depth) fitted on the first half of the episodes (and, with
    `dagger` rounds, on the states each tree meets, as the agent labels them: dagger_data), scored on the
    second, run as the policy from the same starting states -> (the row's "tree", "depth_scan" and
    "smallest_depth_within"; rules.txt and tree.json, of the tree of `depth`)."""
    config, n = policy.config, head.state
    discrete, describe, units = is_discrete(config), _describe(config), input_units(config, head)
    E = ep.alive.shape[1]
    half = E // 2
    columns = np.arange(n) if n else np.flatnonzero(head.active)  # the state's dimensions, else every feature
    y = ep.action if discrete else ep.action.reshape(*ep.alive.shape, -1)
    fit, test = (np.s_[:, :half], np.s_[:, half:])
    depths = list(range(1, max(DEPTH_SCAN, depth) + 1))
    x_fit, y_fit = ep.x[fit][ep.alive[fit]], y[fit][ep.alive[fit]]
    x_test, y_test = ep.x[test][ep.alive[test]], y[test][ep.alive[test]]
    nodes = tree_nodes(depths[-1])
    models, trees, scores = distil([(x_fit, y_fit, None)] * len(depths), x_test, y_test, columns, depths, discrete, nodes)
    if dagger:
        models, trees, scores = dagger_rounds(policy, explainer, ep, (x_fit, y_fit), (models, trees, scores),
                                              (x_test, y_test, columns, depths, discrete, nodes), dagger, key)
    returns = np.asarray(jax.device_get(explainer.trees(policy.params, policy.hparams, policy.env_steps,
                                                        jax.tree.map(jnp.asarray, trees), key)))
    scan = [{"depth": d, "fitted_depth": int(m.get_depth()), "leaves": int(m.get_n_leaves()), "fidelity": f,
             "return": float(r.mean()), "return_std": float(r.std())}
            for d, m, f, r in zip(depths, models, scores, returns)]
    chosen, tree, kind = scan[depth - 1], _tree(trees, depth - 1), "agreement" if discrete else "R^2"
    rules = tree_rules(tree, list(head.names), units, describe)
    agent_return = float(ep.returns.mean())
    head_line = (f"# {title}: a tree of depth at most {depth} from {head.reads} to the agent's actions, fitted on "
                 f"{half} episodes; {kind} {chosen['fidelity']:.3f} on the other {E - half}; return "
                 f"{chosen['return']:.4g} over {E} episodes against the agent's {agent_return:.4g}")
    legend = "# raw units of s; [steps of the fitting episodes at the leaf, and the share where it acts as the agent]"
    write_text(folder / "rules.txt", "\n".join([head_line, legend, *rules]) + "\n")
    write_json(folder / "tree.json", {"env": config.env, "method": config.method, "agent": policy.index,
                                      "reads": head.reads, **chosen, "depth": depth, "fidelity_kind": kind,
                                      "tree": tree_json(tree, list(head.names), describe)})
    within_depth = smallest_within(depths[:DEPTH_SCAN], [s["return"] for s in scan[:DEPTH_SCAN]], agent_return)
    return ({"tree": {**chosen, "fidelity_kind": kind, "rules": rules, "dagger": dagger}, "depth_scan": scan,
             "smallest_depth_within": within_depth}, [folder / "rules.txt", folder / "tree.json"])


def explain_policy(policy: Policy, explainer: Explainer, depth: int, dims: tuple[str, str] | None, seed: int,
                   out: Path, dagger: int = 0) -> dict:
    """Explain one agent (module docstring) into out/agent-NNN/ -> its explain.json row."""
    config, head = policy.config, policy_head_input(policy)
    key = jax.random.fold_in(jax.random.key(seed), policy.agent["seed"])
    ep = collect_episodes(policy, explainer, key)
    n = head.state
    has_g = head.reads in ("g(o)", "an unsupervised bottleneck")
    folder = out / f"agent-{policy.index:03d}"
    folder.mkdir(parents=True, exist_ok=True)
    label = point_label(policy.agent)
    title = f"{config.env} / {config.method}, agent {policy.index} ({label})"
    row = {"agent": policy.index, **policy.agent, "label": label, "evals_done": policy.evals_done,
           "reads": head.reads, "inputs": list(head.names), "episodes": ep.alive.shape[1],
           "steps": int(ep.alive.sum()), "return": float(ep.returns.mean()), "return_std": float(ep.returns.std()),
           "state_mse": float(np.mean(np.square(ep.x[..., :n] - ep.s)[ep.alive])) if has_g else None,
           "sensitivity": None, "read_most": None, "head_matches": None, "maps": [], "cannot": None}
    files = []
    if n:
        found, files = read_and_map(policy, head, explainer, ep, dims, folder, title)
        row.update(found)
    else:
        row["cannot"] = (f"{config.method}'s head reads {len(head.names)} CNN features, not g(o) or s: no policy map "
                         "or sensitivity in the state's terms; the trees split on the features, which have no names")
    distilled, written = distil_policy(policy, head, explainer, ep, depth, key, folder, title, dagger)
    return {**row, **distilled, "files": [str(f) for f in files + written]}


def check_request(episodes: int, depth: int, dagger: int = 0) -> None:
    if episodes < 2:
        raise ConfigError(f"--episodes must be >= 2 (half fit the tree, half score it); got {episodes}")
    if depth < 1:
        raise ConfigError(f"--depth must be >= 1; got {depth}")
    if dagger < 0:
        raise ConfigError(f"--dagger must be >= 0 (rounds; 0: the agent's own episodes alone); got {dagger}")


def explain_run(run_dir: str | Path, agents: list[int] | None = None, episodes: int = 32, dims: str | None = None,
                depth: int = 3, seed: int = 0, out: str | Path | None = None, dagger: int = 0) -> dict:
    """Explain `agents` (default: every agent with a checkpoint) of a run, finished or not, into `out`
    (default RUN/explain/) -> {"run", "env", "method", "algo", "state_names", "episodes", "depth", "seed",
    "num_evals", "agents": a row per agent, "files"}. ConfigError, in one line, for a run without
    checkpoints, an agent it lacks, unknown --dims, depth < 1 or episodes < 2."""
    check_request(episodes, depth, dagger)
    folder = RunFolder(run_dir)
    config, _, done = folder.check_trained(agents or [])
    picked = parse_dims(dims, config)
    if agents is None:
        agents = [i for i, evals in enumerate(done) if evals]
    policies = load_policies(folder.path, agents)
    out = Path(out) if out is not None else explain_dir(folder.path)
    out.mkdir(parents=True, exist_ok=True)
    explainer = explainer_for(config, episodes, max(DEPTH_SCAN, depth))
    rows = [explain_policy(p, explainer, depth, picked, seed, out, dagger) for p in policies]
    result = {"run": str(folder.path), "env": config.env, "method": config.method, "algo": config.algo,
              "state_names": list(config.make_env(pixels=False).state_names), "episodes": episodes, "depth": depth,
              "seed": seed, "dagger": dagger, "num_evals": config.num_evals, "within": WITHIN, "agents": rows}
    write_json(out / EXPLAIN_FILE, result)
    write_text(out / "explain.md", explain_markdown(result, out))
    return {**result, "files": [str(out / EXPLAIN_FILE), str(out / "explain.md")]}


def _pm(values) -> str:
    v = np.asarray([x for x in values if x is not None], np.float64)
    return "-" if not len(v) else (f"{v.mean():.4g}" if len(v) == 1 else f"{v.mean():.4g} +- {v.std():.3g}")


def group_rows(rows: list[dict]) -> dict[str, list[dict]]:
    """The rows by hyperparameters (their label without the seed)."""
    groups: dict[str, list[dict]] = {}
    for row in rows:
        groups.setdefault(row["label"].split(", ", 1)[-1], []).append(row)
    return groups


def explain_markdown(result: dict, out: Path) -> str:
    """explain.md: a table of every agent (and, with several seeds, their mean +- std), then per agent
    what it reads, its maps and its tree's rules."""
    depth = result["depth"]
    text = [f"# What the policy does: {result['env']} / {result['method']}\n",
            f"{len(result['agents'])} agent(s) of `{result['run']}`, each on {result['episodes']} episodes of its "
            f"evaluation policy (seed {result['seed']}). The tree of depth at most {depth} is fitted from what the "
            f"head reads to the agent's actions on the first half of the episodes and scored on the second "
            f"(agreement: the share of steps it acts as the agent; R^2 for continuous actions), then run as the "
            f"policy from the agents' starting states. 'within 10%' is the smallest depth up to {DEPTH_SCAN} whose "
            "tree returns at least the agent's return less 10% of its size.\n",
            f"| agent | reads | return | MSE of g | reads most | depth-{depth} tree fidelity | tree return | "
            "within 10% from depth |", "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for row in result["agents"]:
        mse = "-" if row["state_mse"] is None else f"{row['state_mse']:.3g}"
        most = ", ".join((row["read_most"] or [])[:2]) or "-"
        text.append(f"| {row['agent']} ({row['label']}) | {row['reads']} | {row['return']:.4g} | {mse} | {most} | "
                    f"{row['tree']['fidelity']:.3f} | {row['tree']['return']:.4g} | "
                    f"{row['smallest_depth_within'] or '-'} |")
    groups = group_rows(result["agents"])
    if any(len(g) > 1 for g in groups.values()):
        text += ["\nMean +- std over seeds:\n", f"| agents | seeds | return | MSE of g | depth-{depth} tree fidelity | "
                 "tree return |", "| --- | --- | --- | --- | --- | --- |"]
        for name, rows in groups.items():
            text.append(f"| {name} | {len(rows)} | {_pm(r['return'] for r in rows)} | "
                        f"{_pm(r['state_mse'] for r in rows)} | {_pm(r['tree']['fidelity'] for r in rows)} | "
                        f"{_pm(r['tree']['return'] for r in rows)} |")
    for row in result["agents"]:
        when = unfinished(row["evals_done"], result["num_evals"])
        text.append(f"\n## Agent {row['agent']} ({row['label']}{', ' + when if when else ''})\n")
        if row["sensitivity"]:
            ranked = sorted(row["sensitivity"].items(), key=lambda kv: -kv[1])
            text.append("Sensitivity: " + ", ".join(f"{k} {v:.3g}" for k, v in ranked) + ".\n")
        else:
            text.append(f"{row['cannot']}.\n")
        for entry in row["maps"] + ([{"file": f} for f in row["files"] if f.endswith("sensitivity.png")]):
            text.append(f"![{Path(entry['file']).stem}]({Path(entry['file']).relative_to(out)})")
        tree = row["tree"]
        text.append(f"\nTree of depth {tree['fitted_depth']} on {row['reads']}, {tree['leaves']} leaves: "
                    f"{tree['fidelity_kind']} {tree['fidelity']:.3f}, return {tree['return']:.4g} "
                    f"(agent {row['return']:.4g}); by depth: "
                    + ", ".join(f"{s['depth']}: {s['return']:.4g}" for s in row["depth_scan"]) + ".\n")
        text.append("```\n" + "\n".join(tree["rules"]) + "\n```")
    return "\n".join(text) + "\n"


def format_summary(result: dict) -> str:
    """A line per agent: its return, g's error, what it reads most and its tree."""
    lines = [f"{result['env']} / {result['method']}: {result['episodes']} episodes per agent, "
             f"trees of depth at most {result['depth']}"]
    for row in result["agents"]:
        mse = "" if row["state_mse"] is None else f", MSE of g {row['state_mse']:.4g}"
        most = f"; reads {', '.join(row['read_most'][:2])} most" if row["read_most"] else f"; reads {row['reads']}"
        tree = row["tree"]
        within_text = (f", within 10% from depth {row['smallest_depth_within']}" if row["smallest_depth_within"]
                       else f", no depth up to {DEPTH_SCAN} within 10%")
        lines.append(f"agent {row['agent']} ({row['label']}): return {row['return']:.4g}{mse}{most}; tree "
                     f"{tree['fidelity_kind']} {tree['fidelity']:.3f}, return {tree['return']:.4g}{within_text}")
        lines += [f"    {rule}" for rule in tree["rules"]]
    return "\n".join(lines)
