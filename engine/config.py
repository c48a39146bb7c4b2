"""Typed run configuration: defaults < task file < condition preset < --config FILE < options < --set.

Files are TOML (`configs/`). Every bad key or value raises `ConfigError` with one line naming the
key and what is allowed; the command line turns it into exit code 2.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import configs as _presets  # noqa: E402  (the package whose data the presets are)
from engine._toml import tomllib
from engine.rollout import TRAINING_EPISODE_MODES

#: The presets folder (configs/ of a checkout, or the installed `configs` package).
CONFIG_DIR = Path(_presets.__file__).resolve().parent


class ConfigError(ValueError):
    """A one-line message naming the offending key."""


@dataclass
class TaskConfig:
    id: str = "Swimmer-v5"
    """Task id: a Gymnasium v5 locomotion task or a han/... task (see envs.TASKS)."""
    kwargs: dict = field(default_factory=dict)
    """Keyword arguments of the task (Gymnasium's names: ctrl_cost_weight, reset_noise_scale, ...)."""
    steps: int = 1000
    """Environment steps per rollout."""
    episode: str = "stop"
    """After a termination: "stop" (nothing afterwards counts) or "reset" (autoreset, keep summing)."""
    action_clip: float = 1.0
    """Actions are clipped to [-action_clip, action_clip]."""


@dataclass
class PolicyConfig:
    kind: str = "hebbian"
    """Controller: a policy kind of `engine.policies`: "hebbian" (HNN/HAN), "static" (evolved MLP), "gru"."""
    hidden: int | list = 16
    """Hidden units: one layer's width, or a list of widths (e.g. [32, 32]; HAN and static MLP), the GRU's
    state size; 0: match the HAN's parameter count."""
    normalization: str = "max"
    """Hebbian weight normalization: "max" (HAN), "none" (plain HNN), "clip" or "oja"."""
    window: int = 1
    """M: pre/post activities are means over the last M forward passes."""
    update_every: int = 1
    """tau: Hebbian update every tau steps (t = 0, tau, 2tau, ...); overridden by hebb_hz."""
    hebb_hz: float = 0.0
    """If > 0, update_every = floor(f_NN / hebb_hz) with f_NN = 1 / task dt."""
    rule: str = "eta_abcd"
    """"eta_abcd" (A, B, C, D and eta evolved per weight) or "abcd" (constant eta)."""
    eta: float = 0.05
    """The constant learning rate of rule "abcd"."""
    clip: float = 5.0
    """Elementwise update bound of normalization "clip"."""
    bias: bool = False
    """Static MLP only: layers with bias terms."""
    dtype: str = "float32"
    """Arithmetic of the policy kernels: "float32" or "float64"."""
    init_weight_range: float = 0.1
    """Plastic weights start each rollout at W0 ~ U(-r, r) (the paper: 0.1; its switching runs: 1.0)."""


@dataclass
class StrategyConfig:
    name: str = "simple-es"
    """A registered strategy (simple-es, openai-es, cma-es) or "package.module:ClassName"."""
    population: int = 128
    """Genomes per generation."""
    params: dict = field(default_factory=dict)
    """Hyperparameters of the strategy: the fields of its Params (e.g. sigma_init, elite_ratio, lrate_init)."""
    init_range: float = 1.0
    """Initial mean ~ U(-r, r) for Hebbian coefficients (paper: 1.0); static nets use 0.1."""


@dataclass
class BackendConfig:
    shards: int = 1
    """Contiguous population shards, one batch each; obs statistics merge in shard order, so results depend on
    shards, not on where they run."""


@dataclass
class EvolveConfig:
    task: TaskConfig = field(default_factory=TaskConfig)
    policy: PolicyConfig = field(default_factory=PolicyConfig)
    strategy: StrategyConfig = field(default_factory=StrategyConfig)
    backend: BackendConfig = field(default_factory=BackendConfig)
    """How the population is split for evaluation (where it runs is a command-line choice: --backend)."""
    generations: int = 500
    """Generations to run."""
    repeats: int = 4
    """Rollouts per genome; fitness is their mean return."""
    seed: int = 0
    """Run seed: every random number of the run derives from it."""
    threads: int = 0
    """Threads for physics and kernels (0: all cores)."""
    init_weights: str = "per-rollout"
    """W0 ~ U(-0.1, 0.1) "per-rollout" (redrawn every rollout) or "per-slot" (fixed per population slot)."""
    obs_norm: bool = True
    """Running observation normalization, shared by the population, frozen during a generation."""
    obs_clip: float = 10.0
    """Normalized observations are clipped to [-obs_clip, obs_clip] (0: no clipping)."""
    condition: str = ""
    """Name of the preset this config came from (A-E, static, static-bias, gru), for the record."""
    eval_every: int = 0
    """Every this many generations the best genome so far is evaluated on eval_rollouts held-out
    seeds, logged beside the training fitness (0: never)."""
    eval_rollouts: int = 10
    """Rollouts of those evaluations (environment and W0 seeds training never uses)."""


INIT_WEIGHT_MODES = ("per-rollout", "per-slot")


def conditions() -> tuple[str, ...]:
    """The named presets: one file each in configs/conditions/ (A-E, static, static-bias, gru, ...)."""
    return tuple(sorted(path.stem for path in presets("conditions").glob("*.toml")))


# -- generic dataclass <-> dict ----------------------------------------------------------------
def _hints(cls) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def to_dict(config) -> dict:
    return dataclasses.asdict(config)


def differing_keys(a: dict, b: dict, prefix: str = "") -> list[str]:
    """The dotted keys ('policy.window') whose values differ between two nested dicts, sorted."""
    out = []
    for key in sorted(set(a) | set(b)):
        if isinstance(a.get(key), dict) and isinstance(b.get(key), dict):
            out.extend(differing_keys(a[key], b[key], f"{prefix}{key}."))
        elif a.get(key) != b.get(key):
            out.append(f"{prefix}{key}")
    return out


def _coerce(key: str, value: Any, kind: Any) -> Any:
    """Check one value against its declared type (ints accept integral floats from TOML/CLI)."""
    if kind is bool:
        if isinstance(value, bool):
            return value
        raise ConfigError(f"{key} must be true or false; got {value!r}")
    if kind is int:
        whole = isinstance(value, int) or (isinstance(value, float) and math.isfinite(value) and value.is_integer())
        if isinstance(value, bool) or not whole:
            raise ConfigError(f"{key} must be an integer; got {value!r}")
        return int(value)
    if kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ConfigError(f"{key} must be a finite number; got {value!r}")
        return float(value)
    if kind is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key} must be a string; got {value!r}")
        return value
    if kind == int | list:  # a width or a list of widths
        if isinstance(value, list):
            return [_coerce(f"{key}[{i}]", v, int) for i, v in enumerate(value)]
        return _coerce(key, value, int)
    if kind is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{key} must be a table of key = value; got {value!r}")
        return dict(value)
    raise AssertionError(kind)


def merge(config, overrides: dict, prefix: str = ""):
    """Return a copy of `config` with the (nested) `overrides` applied and type-checked."""
    config = copy.deepcopy(config)
    hints = _hints(type(config))
    for key, value in overrides.items():
        name = f"{prefix}{key}"
        if key not in hints:
            allowed = ", ".join(f"{prefix}{k}" for k in hints)
            raise ConfigError(f"unknown key {name!r}; allowed: {allowed}")
        kind = hints[key]
        if dataclasses.is_dataclass(kind):
            if not isinstance(value, dict):
                raise ConfigError(f"{name} must be a table; got {value!r}")
            setattr(config, key, merge(getattr(config, key), value, f"{name}."))
        elif kind is dict:
            current = dict(getattr(config, key))
            current.update(_coerce(name, value, dict))
            setattr(config, key, current)
        else:
            setattr(config, key, _coerce(name, value, kind))
    return config


def from_dict(data: dict, import_user_code: bool = False) -> EvolveConfig:
    """A config from stored data (a run folder's config.json, a worker's copy). A user strategy it
    names (package.module:ClassName) is not imported unless import_user_code: opening a run folder
    must never run code the folder names."""
    return validate(merge(EvolveConfig(), data), import_user_code=import_user_code)


def parse_assignment(text: str) -> dict:
    """`policy.window=10` -> {"policy": {"window": 10}}; the value is read as TOML (strings may be bare)."""
    if "=" not in text:
        raise ConfigError(f"--set expects key=value; got {text!r}")
    key, raw = (part.strip() for part in text.split("=", 1))
    if not key:
        raise ConfigError(f"--set expects key=value; got {text!r}")
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    nested: dict = {}
    node = nested
    parts = key.split(".")
    for part in parts[:-1]:
        node = node.setdefault(part, {})
    node[parts[-1]] = value
    return nested


def load_file(path: Path | str) -> dict:
    path = Path(path)
    try:
        with open(path, "rb") as handle:
            return tomllib.load(handle)
    except FileNotFoundError:
        raise ConfigError(f"config file {str(path)!r} does not exist") from None
    except tomllib.TOMLDecodeError as error:
        raise ConfigError(f"config file {str(path)!r} is not valid TOML: {error}") from None
    except UnicodeDecodeError:
        raise ConfigError(f"config file {str(path)!r} is not UTF-8 text (TOML files are)") from None
    except IsADirectoryError:
        raise ConfigError(f"config file {str(path)!r} is a folder, not a TOML file") from None
    except OSError as error:
        raise ConfigError(f"config file {str(path)!r} cannot be read ({error.strerror or error})") from None


def presets(folder: str) -> Path:
    """A folder of the presets; ConfigError when an install lost them (a wheel without its data)."""
    path = CONFIG_DIR / folder
    if not path.is_dir() or not any(path.glob("*.toml")):
        raise ConfigError(f"the presets {path} are missing from this installation; reinstall han (pip install ...)")
    return path


def task_file(task_id: str) -> Path | None:
    """configs/tasks/<name>.toml for a task id such as "HalfCheetah-v5" or "han/Go1Walk-v0" (None for
    a task without presets, such as han/PendulumCheetah-v0)."""
    stem = task_id.split("/")[-1].split("-v")[0].lower()
    path = presets("tasks") / f"{stem}.toml"
    return path if path.exists() else None


def condition_file(name: str) -> Path:
    _check_choice("condition", name, conditions())
    return CONFIG_DIR / "conditions" / f"{name}.toml"


def resolve(
    task: str | None = None,
    condition: str | None = None,
    config_file: str | None = None,
    options: dict | None = None,
    assignments: tuple[str, ...] = (),
) -> EvolveConfig:
    """Build the run's config from its layers, lowest first; see the module docstring."""
    config = EvolveConfig()
    layers: list[dict] = []
    file_layer = load_file(config_file) if config_file else {}
    task_id = task or file_layer.get("task", {}).get("id") or config.task.id
    path = task_file(task_id)
    if path is not None:
        layers.append(load_file(path))
    layers.append({"task": {"id": task_id}})
    condition = condition or file_layer.get("condition") or None
    if condition:
        layers.append(load_file(condition_file(condition)))
        layers.append({"condition": condition})
    layers.append(file_layer)
    layers.append(options or {})
    layers.extend(parse_assignment(a) for a in assignments)
    for layer in layers:
        config = merge(config, layer)
    return validate(config)


def _check_choice(key: str, value: str, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        raise ConfigError(f"{key} must be one of {', '.join(allowed)}; got {value!r}")


def _check_min(key: str, value, minimum) -> None:
    if value < minimum:
        raise ConfigError(f"{key} must be >= {minimum}; got {value!r}")


def _check_finite(config, prefix: str = "") -> None:
    """Every number field is finite (merge checks what comes from files; this what code builds)."""
    for item in dataclasses.fields(config):
        value, name = getattr(config, item.name), f"{prefix}{item.name}"
        if dataclasses.is_dataclass(value):
            _check_finite(value, f"{name}.")
        elif isinstance(value, float) and not math.isfinite(value):
            raise ConfigError(f"{name} must be a finite number; got {value!r}")


def is_user_strategy(name: str) -> bool:
    """Whether strategy.name points at user code (package.module:ClassName) rather than the registry."""
    from engine import strategies

    return name not in strategies.REGISTRY


def validate(config: EvolveConfig, import_user_code: bool = True) -> EvolveConfig:
    import envs  # the registry of task ids
    from engine.policies import POLICY_KINDS
    from kernels._common import DTYPES, NORMALIZATIONS, RULES

    _check_finite(config)
    if config.task.id not in envs.TASKS:
        raise ConfigError(f"task.id must be one of {', '.join(sorted(envs.TASKS))}; got {config.task.id!r}")
    _check_choice("task.episode", config.task.episode, TRAINING_EPISODE_MODES)
    _check_min("task.steps", config.task.steps, 1)
    if not config.task.action_clip > 0:
        raise ConfigError(f"task.action_clip must be > 0; got {config.task.action_clip!r}")
    policy = config.policy
    _check_choice("policy.kind", policy.kind, tuple(POLICY_KINDS))
    _check_choice("policy.normalization", policy.normalization, NORMALIZATIONS)
    _check_choice("policy.rule", policy.rule, RULES)
    _check_choice("policy.dtype", policy.dtype, tuple(DTYPES))
    if isinstance(policy.hidden, list):
        if not policy.hidden or min(policy.hidden) < 1:
            raise ConfigError(f"policy.hidden as a list must hold widths >= 1; got {policy.hidden!r}")
        if policy.kind == "gru":
            raise ConfigError(f"policy.hidden must be one width for policy.kind 'gru'; got {policy.hidden!r}")
    else:
        _check_min("policy.hidden", policy.hidden, 0)
    _check_min("policy.window", policy.window, 1)
    _check_min("policy.update_every", policy.update_every, 1)
    _check_min("policy.hebb_hz", policy.hebb_hz, 0.0)
    if not (policy.clip > 0 and math.isfinite(policy.clip)):
        raise ConfigError(f"policy.clip must be a positive number; got {policy.clip!r}")
    if not (
        isinstance(policy.init_weight_range, (int, float))
        and policy.init_weight_range > 0
        and math.isfinite(policy.init_weight_range)
    ):
        raise ConfigError(f"policy.init_weight_range must be a positive number; got {policy.init_weight_range!r}")
    if not config.strategy.init_range > 0:
        raise ConfigError(f"strategy.init_range must be a positive number; got {config.strategy.init_range!r}")
    _check_min("strategy.population", config.strategy.population, 2)
    _check_min("backend.shards", config.backend.shards, 1)
    if config.backend.shards > config.strategy.population:
        raise ConfigError(
            f"backend.shards must be <= strategy.population ({config.strategy.population}); got {config.backend.shards}"
        )
    _check_min("generations", config.generations, 1)
    _check_min("repeats", config.repeats, 1)
    _check_min("seed", config.seed, 0)
    _check_min("threads", config.threads, 0)
    _check_min("obs_clip", config.obs_clip, 0.0)
    _check_min("eval_every", config.eval_every, 0)
    _check_min("eval_rollouts", config.eval_rollouts, 1)
    _check_choice("init_weights", config.init_weights, INIT_WEIGHT_MODES)
    if config.condition:
        _check_choice("condition", config.condition, conditions())
    from engine import strategies

    if is_user_strategy(config.strategy.name) and not import_user_code:
        # checked when the user names it again (resume asks for it), never imported from a file
        module, sep, attribute = config.strategy.name.partition(":")
        if not (
            sep and module and attribute and all(p.isidentifier() for p in (*module.split("."), *attribute.split(".")))
        ):
            raise ConfigError(
                f"strategy.name must be a registered strategy or package.module:ClassName; got {config.strategy.name!r}"
            )
        return config
    try:
        strategy = strategies.resolve(config.strategy.name)
    except ValueError as error:
        raise ConfigError(str(error)) from None
    try:
        strategy.check_population(config.strategy.population)
    except ValueError as error:
        raise ConfigError(f"strategy.population: {error}") from None
    try:  # the keys of strategy.params are the fields of the strategy's Params
        strategies.check_hyperparameters(config.strategy.name, config.strategy.params)
    except ValueError as error:
        raise ConfigError(f"strategy.params: {str(error).removeprefix('strategy: ')}") from None
    return config


def update_every(policy: PolicyConfig, dt: float) -> int:
    """tau in steps: from hebb_hz when given (floor(f_NN / f_hebb), at least 1), else update_every."""
    if policy.hebb_hz > 0:
        return max(1, math.floor((1.0 / dt) / policy.hebb_hz + 1e-9))
    return policy.update_every
