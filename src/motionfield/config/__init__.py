"""Typed configuration: Hydra composes ``conf/``; every group is validated against a dataclass.

Each component defines its config dataclass next to its code and registers it::

    @dataclass
    class SimgenConfig:
        num_train: int = 64
        def __post_init__(self):
            check(self.num_train >= 0, "simgen.num_train", self.num_train, "must be >= 0")
    register_group("simgen", SimgenConfig)

``load()`` composes ``conf/config.yaml`` (the same composition DVC writes to ``params.yaml``) and returns a
``Config`` whose attributes are the typed group instances. An unknown key, a wrong type or an invalid value
fails with one line naming the key and the value (:class:`ConfigError`).
"""
from __future__ import annotations

import dataclasses
import importlib
from pathlib import Path
from typing import Any, Iterable

from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

REPO_ROOT = Path(__file__).resolve().parents[3]
CONF_DIR = REPO_ROOT / "conf"
PARAMS_FILE = REPO_ROOT / "params.yaml"

# Modules that register a config group (imported lazily by ``schema()``); one line per component.
_COMPONENT_MODULES: tuple[str, ...] = (
    "motionfield.config.common",
    "motionfield.simgen.config",
    "motionfield.sim.config",
    "motionfield.estimator.config",
    "motionfield.label.config",
    "motionfield.evaluation.estimator_config",
    "motionfield.policy.config",
    "motionfield.evaluation.config",
)

_GROUPS: dict[str, type] = {}
_CHECKS: list = []


class ConfigError(ValueError):
    """A configuration value is unknown, mistyped or invalid. The message is one line."""


def check(cond: bool, key: str, value: Any, why: str) -> None:
    """Raise :class:`ConfigError` ``"<key>=<value>: <why>"`` unless ``cond``."""
    if not cond:
        raise ConfigError(f"{key}={value!r}: {why}")


def register_group(name: str, cls: type) -> type:
    """Register dataclass ``cls`` as the schema of top-level config group ``name``."""
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"config group {name!r}: {cls!r} is not a dataclass")
    prev = _GROUPS.get(name)
    if prev is not None and prev.__qualname__ != cls.__qualname__:
        raise ValueError(f"config group {name!r} registered twice ({prev.__qualname__}, {cls.__qualname__})")
    _GROUPS[name] = cls
    return cls


def register_check(fn):
    """Register ``fn(cfg)``: a check across groups, run on every validated config (raise ConfigError)."""
    _CHECKS.append(fn)
    return fn


def groups() -> dict[str, type]:
    """All registered groups (imports the component config modules on first use)."""
    for mod in _COMPONENT_MODULES:
        importlib.import_module(mod)
    return dict(_GROUPS)


_SCHEMA_CACHE: dict[tuple[str, ...], type] = {}


def schema() -> type:
    """The root ``Config`` dataclass: one field per registered group."""
    g = groups()
    key = tuple(sorted(g))
    if key not in _SCHEMA_CACHE:
        fields = [(name, cls, dataclasses.field(default_factory=cls)) for name, cls in sorted(g.items())]
        _SCHEMA_CACHE[key] = dataclasses.make_dataclass("Config", fields, frozen=False)
    return _SCHEMA_CACHE[key]


def _one_line(err: OmegaConfBaseException) -> str:
    key = getattr(err, "full_key", None) or ""
    msg = str(err).splitlines()[0]
    if isinstance(err, Exception) and "not in struct" in str(err).lower() or "Key '" in msg and "not in" in msg:
        return f"{key or msg}: unknown config key"
    return f"{key}: {msg}" if key else msg


def validate(cfg: DictConfig | dict) -> Any:
    """Check a composed config against the registered schema; return the typed ``Config``."""
    if not isinstance(cfg, DictConfig):
        cfg = OmegaConf.create(cfg)
    cfg = cfg.copy()
    if "hydra" in cfg:
        with _open(cfg):
            cfg.pop("hydra")
    base = OmegaConf.structured(schema())
    try:
        merged = OmegaConf.merge(base, cfg)
        typed = OmegaConf.to_object(merged)
    except ConfigError:
        raise
    except OmegaConfBaseException as err:
        raise ConfigError(_one_line(err)) from None
    for fn in _CHECKS:
        fn(typed)
    return typed


class _open:
    def __init__(self, cfg: DictConfig):
        self.cfg = cfg

    def __enter__(self):
        OmegaConf.set_struct(self.cfg, False)

    def __exit__(self, *exc):
        OmegaConf.set_struct(self.cfg, True)


def compose(overrides: Iterable[str] = (), preset: str | None = None, config_dir: Path | None = None) -> DictConfig:
    """Compose ``conf/config.yaml`` with Hydra overrides (``preset`` is ``experiment=<preset>``); a bad override
    (unknown key, syntax) raises :class:`ConfigError`."""
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    ov = list(overrides)
    if preset is not None:
        ov = [f"experiment={preset}", *ov]
    was = GlobalHydra.instance().is_initialized()
    if was:  # inside a running Hydra app: compose in a fresh context
        saved = GlobalHydra.instance().hydra
        GlobalHydra.instance().clear()
    from hydra.errors import HydraException

    try:
        with initialize_config_dir(str(config_dir or CONF_DIR), version_base="1.3"):
            cfg = hydra_compose(config_name="config", overrides=ov)
    except HydraException as err:
        raise ConfigError(f"overrides {ov}: {str(err).splitlines()[0]}") from None
    finally:
        if was:
            GlobalHydra.instance().initialize(saved)
    OmegaConf.resolve(cfg)
    return cfg


def load(overrides: Iterable[str] = (), preset: str | None = None) -> Any:
    """Compose and validate; the typed config used by library code and tests."""
    return validate(compose(overrides, preset))


def to_dict(cfg: Any) -> dict:
    """Typed config -> plain nested dict (for logging / checkpoints)."""
    return OmegaConf.to_container(OmegaConf.structured(cfg), resolve=True)


def from_dict(d: dict) -> Any:
    """Plain dict (e.g. from a checkpoint) -> typed config (validated)."""
    return validate(OmegaConf.create(d))


def dump_params(path: Path = PARAMS_FILE, overrides: Iterable[str] = ()) -> Path:
    """Write ``params.yaml`` exactly as ``dvc exp run`` does (DVC's own Hydra composition)."""
    from dvc.utils.hydra import compose_and_dump

    compose_and_dump(path, str(CONF_DIR), None, "config", str(REPO_ROOT), list(overrides))
    return Path(path)
