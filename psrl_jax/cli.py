"""What the command lines share: the trainer's flags, their checks, and how a run ends in a shell."""

from __future__ import annotations

import argparse
import contextlib
import sys
import time
from pathlib import Path

import psrl_jax
from psrl_jax import checkpoint, compilation_cache, envs, runner
from psrl_jax.config import Config, ConfigError, check_env, config_from_flags, describe_keys, parse_overrides
from psrl_jax.errors import Interrupted, RunFailed
from psrl_jax.experiment import ENVS
from psrl_jax.loggers import LOGGERS, make_loggers
from psrl_jax.methods import METHODS
from psrl_jax.observers import Observer, Observers, ProgressBar, RunResult
from psrl_jax.run_folder import RunFolder


def numbers(kind):
    """An argparse type: a number or a comma list of them -> a list."""
    def parse(text: str):
        try:
            return [kind(v) for v in text.split(",") if v.strip()]
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a {kind.__name__} or a comma list, got {text!r}")
    return parse


class _ListKeys(argparse.Action):
    """--list-keys: print every config key (config.describe_keys) and exit, as --help does."""

    def __init__(self, option_strings, dest, **kwargs):
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS,
                         help="print every config key (--set KEY=VALUE) with its default, range and doc, and exit")

    def __call__(self, parser, namespace, values, option_string=None):
        print(describe_keys())
        parser.exit()


def parser(prog: str, description: str, **options) -> argparse.ArgumentParser:
    """An argparse parser of a psrl-jax command line, with --version."""
    p = argparse.ArgumentParser(prog=prog, description=description, **options)
    p.add_argument("--version", action="version", version=f"psrl-jax {psrl_jax.__version__}")
    p.add_argument("--no-compile-cache", action="store_true",
                   help=f"compile every program afresh: keep none in the compilation cache (default "
                        f"{compilation_cache.default_folder()}; ${compilation_cache.ENV_VAR}=off or a folder)")
    return p


def experiment_parser(prog: str, description: str) -> argparse.ArgumentParser:
    """`parser` with the flags of a command over the paper's envs (reproduce, tune): --envs, --set,
    --total-steps, --no-progress (read back by `experiment_args`)."""
    p = parser(prog, description)
    p.add_argument("--envs", default=None, help=f"comma list of envs (default all: {','.join(ENVS)})")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config key for every env and method (repeatable)")
    p.add_argument("--total-steps", type=int, default=None, help="env steps per agent (default: each env's config)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    return p


def experiment_args(a, envs=ENVS) -> tuple[list[str], dict]:
    """The envs of `experiment_parser`'s --envs (not given: `envs`), each checked, and the overrides of
    --set and --total-steps. ConfigError for an unknown env or a bad --set."""
    given = ",".join(envs) if a.envs is None else a.envs
    names = [e.strip() for e in given.split(",") if e.strip()]
    for name in names or [given]:
        check_env(name)
    overrides = parse_overrides(a.set)
    if a.total_steps is not None:
        overrides["total_steps"] = a.total_steps
    return names, overrides


@contextlib.contextmanager
def compile_cache(a):
    """The compilation cache of a command's parsed flags, active while the block runs; yields the
    line that says where it is (the plan prints it)."""
    folder = compilation_cache.chosen_folder(a.no_compile_cache)
    with compilation_cache.keep_compiled(folder):
        yield compilation_cache.describe(folder)


def run_experiment_command(p: argparse.ArgumentParser, argv, body, saved: str) -> int:
    """A command over the paper's envs (reproduce, tune): parse argv, keep compiled programs in the cache,
    run body(parsed flags, the cache's line for the plan) -> its exit code. Bad input: one line, exit code
    2; a signal or a Ctrl-C: how to continue, from the last checkpoints of `saved` (its runs), exit code 130."""
    a = p.parse_args(argv)
    with compile_cache(a) as cache:
        try:
            return body(a, cache)
        except ConfigError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        except Interrupted as e:
            print(f"\n{e}. Rerun the same command to continue.", file=sys.stderr)
            return 130
        except KeyboardInterrupt:  # a Ctrl-C while compiling, or a second one while training
            print(f"\naborted by Ctrl-C; rerun the same command to continue from the {saved}' last checkpoints",
                  file=sys.stderr)
            return 130


def run_command(p: argparse.ArgumentParser, argv, body, errors: tuple = (ConfigError,)) -> int:
    """A command that reads a run: parse argv, keep compiled programs in the cache, run body(parsed flags)
    -> its exit code; one of `errors` is bad input: one line, exit code 2."""
    a = p.parse_args(argv)
    with compile_cache(a):
        try:
            return body(a)
        except errors as e:
            print(f"error: {e}", file=sys.stderr)
            return 2


def training_parser(prog: str, description: str) -> argparse.ArgumentParser:
    """The trainer's flags (psrl_jax.train; psrl_jax.sweep takes them too)."""
    p = parser(prog, description)
    p.add_argument("--env", help=f"one of {', '.join(envs.names())}")
    p.add_argument("--method", default=None, help=f"one of {', '.join(METHODS)} (default psrl)")
    p.add_argument("--algo", default=None, help="ddqn or ppo (default: the env's, from its config)")
    p.add_argument("--k", type=numbers(int), default=None, help="latent features K: an int or a comma list (vmapped)")
    p.add_argument("--beta", type=numbers(float), default=None, help="supervised weight: a float or a comma list")
    p.add_argument("--pretrain-frac", type=numbers(float), default=None,
                   help="repr-first, policy-first: fraction of training before the switch; a float or a comma list")
    p.add_argument("--seeds", type=int, default=1, help="seeds per (K, beta), vmapped")
    p.add_argument("--seed", type=int, default=0, help="first seed")
    p.add_argument("--total-steps", type=int, default=None, help="env steps per agent")
    p.add_argument("--config", default=None, help="YAML config file (default: configs/<env>.yaml)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config key (repeatable; --list-keys lists them)")
    p.add_argument("--list-keys", action=_ListKeys)
    p.add_argument("--out", default=None, help="output folder (default: runs/<env>-<method>-<time>)")
    p.add_argument("--resume", default=None, metavar="DIR", help="continue the interrupted run in DIR")
    p.add_argument("--chunk", type=int, default=None, help="agents per vmapped group (default: as many as fit)")
    p.add_argument("--dry-run", action="store_true", help="print the plan (agents, memory per agent, groups) and exit")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--log", action="append", default=[], choices=list(LOGGERS),
                   help="also log the curves for tensorboard (RUN/tensorboard/) or wandb (offline unless WANDB_MODE "
                        "says otherwise); repeatable; with --resume too")
    return p


def _no_effect(flag: str, method: str, have: str, with_it) -> ConfigError:
    return ConfigError(f"--{flag} has no effect with method {method} ({have}); methods with one: "
                       + ", ".join(m for m, v in METHODS.items() if with_it(v)))


def config_from_args(a) -> tuple[Config, dict]:
    """The config and the grid (of --k, --beta, --pretrain-frac) of the trainer's parsed flags;
    ConfigError for the first bad one."""
    check_env(a.env)
    if a.seeds < 1:
        raise ConfigError(f"--seeds must be >= 1; got {a.seeds}")
    if a.chunk is not None and a.chunk < 1:
        raise ConfigError(f"--chunk must be >= 1; got {a.chunk}")
    ks, betas, fracs = a.k or None, a.beta or None, a.pretrain_frac or None
    config = config_from_flags(a.env, a.config, parse_overrides(a.set), method=a.method, algo=a.algo,
                               total_steps=a.total_steps, k=max(ks) if ks else None)
    for k in ks or []:
        if not 0 <= k <= config.k_max:
            raise ConfigError(f"k must be in [0, k_max={config.k_max}]; got {k}")
    for b in betas or []:
        if b < 0:
            raise ConfigError(f"beta must be >= 0; got {b}")
    method = METHODS[config.method]
    if betas and not method.supervised:
        raise _no_effect("beta", config.method, "no supervised loss", lambda m: m.supervised)
    if ks and any(ks) and not method.bottleneck:
        raise _no_effect("k", config.method, "no latent head", lambda m: m.bottleneck)
    if fracs and not method.pretrain:
        raise ConfigError(f"--pretrain-frac has no effect with method {config.method}; "
                          "methods with one: " + ", ".join(m for m, v in METHODS.items() if v.pretrain))
    for f in fracs or []:
        if not 0 <= f <= 1:
            raise ConfigError(f"--pretrain-frac must be in [0, 1]; got {f}")
    grid = {name: values for name, values in (("k", ks), ("beta", betas), ("pretrain_frac", fracs)) if values}
    return config, grid


def parse_grid(items: list[str]) -> dict[str, list]:
    """--grid items ['k=0,1', 'lr=1e-4,3e-4'] -> {'k': [0, 1], 'lr': [0.0001, 0.0003]} (values read as
    YAML, unchecked: grid_search.check_grid checks them)."""
    grid = {}
    for item in items:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ConfigError(f"--grid expects KEY=V1,V2,...; got {item!r}")
        if key in grid:
            raise ConfigError(f"--grid {key} is given twice; list its values in one --grid {key}=V1,V2,...")
        grid[key] = [parse_overrides([f"{key}={v}"])[key] for v in text.split(",") if v.strip()]
    return grid


def load_resumed(path: str) -> tuple[RunFolder, Config, list[dict], int | None]:
    """--resume DIR -> (its folder, config, agents, chunk); ConfigError if no run is there."""
    folder = RunFolder(path)
    if not folder.holds_run():
        raise ConfigError(f"--resume: {path} holds no run (no {folder.spec_file.name})")
    return (folder, *folder.load_spec())


def run_for_shell(config: Config, agents: list[dict], folder: RunFolder, progress: bool, chunk, command: str,
                  observer: Observer | None = None, log: list[str] = ()) -> tuple[RunResult | None, int | None]:
    """runner.run_agents with a progress bar, `observer` and the loggers named in `log` -> (result, None),
    or (None, exit code) once the reason the run stopped is printed: 130 on a signal (with the `--resume`
    line of `command`) or a Ctrl-C that aborts, 3 on a RunFailed, 2 on a checkpoint this version cannot
    resume, a broken file or a folder in use."""
    bar = ProgressBar(config.num_evals, progress)
    out = folder.path
    try:
        try:
            watchers = Observers([bar, observer, *make_loggers(list(log), folder, config, agents)])
            return runner.run_agents(config, agents, folder, watchers, chunk), None
        finally:
            bar.close()
    except Interrupted as e:
        print(f"\n{e}. Resume with: python -m {command} --resume {out}", file=sys.stderr)
    except KeyboardInterrupt:  # a Ctrl-C while compiling, or a second one while training
        kept = (f"; the last checkpoint is kept: python -m {command} --resume {out} continues from it"
                if folder.has_checkpoint() else " before the run's first checkpoint")
        print(f"\naborted by Ctrl-C{kept}", file=sys.stderr)
    except RunFailed as e:
        print(f"\nerror: {e}", file=sys.stderr)
        return None, 3
    except (checkpoint.Incompatible, ConfigError) as e:  # ConfigError: a broken file, a folder in use
        print(f"error: {e}", file=sys.stderr)
        return None, 2
    return None, 130


def default_out(kind: str) -> Path:
    """runs/<kind>-<time>: an output folder that no earlier run holds."""
    return Path(f"runs/{kind}-{time.strftime('%Y%m%d-%H%M%S')}")
