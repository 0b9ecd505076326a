"""A campaign spec: distributions of scenario parameters, a seed and N (see campaign.example.toml).

Scenario ``i`` is drawn from ``numpy.random.default_rng([seed, i])`` alone, parameters in a
fixed canonical order, so it depends only on (spec, seed, index): not on N, the chunking or
the machine it runs on.  A value in the spec is a constant, or one of
``{dist = "uniform", low, high}``, ``{dist = "loguniform", low, high}``,
``{dist = "normal", mean, sd}`` (clipped to the parameter's range) or ``{choice = [...]}``.

The plant spread: the [plant] parameters are factors on Table 1 that make the *arm*
(``ArmParams().scaled(**factors)``, exact Coulomb friction); the controller keeps Table 1
with its smoothed Coulomb term as its nominal model, so a factor of 1.3 on m1 is 30 % of
mass the controller does not know of.  Same convention as the controller's nominal error
(``controller.config.with_nominal_error``), which scales what it believes instead.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from controller.config import ControllerConfig
from controller.trajectory import Trajectory
from plant_emulator.physics.arm import PlantConfig
from plant_emulator.physics.current import CurrentConfig
from uwarm_common.arm_model import MODELS, ArmParams
from uwarm_common.config import ConfigError, Range, load_toml, shown
from uwarm_hil.experiments.experiment import NOMINAL_SMOOTHING
from uwarm_hil.experiments.gains import scaled_gains
from uwarm_hil.simulation.batch.records import BATCH_LAWS
from uwarm_hil.simulation.batch.sim import Case

# section -> parameter -> (lowest, highest, default): the canonical draw order
PARAMETERS: dict[str, dict[str, tuple[float, float, Any]]] = {
    "law": {"law": (0, 0, "sm_pidfc_exp"), "gain_scale": (0.01, 100.0, 1.0),
            "lam": (0.1, 1000.0, 10.0)},
    "plant": {name: (0.05, 20.0, 1.0) for name in
              ("m1", "m2", "added_mass_scale", "cd1", "cd2", "kc1", "kc2", "kv1", "kv2",
               "l1", "l2", "r1", "r2", "rho")},
    "current": {"speed": (0.0, 3.0, 0.0), "direction_deg": (-360.0, 360.0, 0.0),
                "gm_sigma": (0.0, 1.0, 0.0), "gm_tau": (0.05, 1000.0, 5.0)},
    "encoder": {"bits": (8, 23, 20), "noise_counts": (0.0, 1000.0, 0.0)},
    "bus": {"drop_rate": (0.0, 0.5, 0.0)},
    "trajectory": {"amplitude1": (-math.pi, math.pi, 0.5), "amplitude2": (-math.pi, math.pi, 0.5),
                   "period": (0.5, 1000.0, 10.0)},
}
for _k in ("kc1", "kc2", "kv1", "kv2", "cd1", "cd2", "added_mass_scale"):
    PARAMETERS["plant"][_k] = (0.0, 20.0, 1.0)
INTEGER = {("encoder", "bits")}
TOP = {"name": "campaign", "seed": 1, "n": 100, "duration_s": 10.0, "plant_model": "paper",
       "measurement": "encoder", "failure_threshold_percent": 1.0, "chunk_size": 0}
# [campaign]'s numeric keys: finite and in range (ints where the default is one)
TOP_BOUNDS: dict[str, Range] = {
    "seed": Range(0, 2**63 - 1), "n": Range(1, 10**8), "chunk_size": Range(0, 10**8),
    "duration_s": Range(0.01, 3600.0, unit="s"),
    "failure_threshold_percent": Range(0.0, 1e6, unit="%"),
}


@dataclass(frozen=True)
class Dist:
    kind: str  # const, uniform, loguniform, normal, choice
    a: Any = None
    b: Any = None
    values: tuple[Any, ...] = ()

    def draw(self, rng: np.random.Generator, lo: float, hi: float) -> Any:
        if self.kind == "const":
            return self.a
        if self.kind == "uniform":
            return float(rng.uniform(self.a, self.b))
        if self.kind == "loguniform":
            return float(math.exp(rng.uniform(math.log(self.a), math.log(self.b))))
        if self.kind == "normal":
            return float(min(max(rng.normal(self.a, self.b), lo), hi))
        return self.values[int(rng.integers(len(self.values)))]

    @property
    def varies(self) -> bool:
        return self.kind != "const" and not (self.kind == "choice" and len(self.values) == 1)

    def describe(self) -> str:
        if self.kind == "const":
            return repr(self.a)
        if self.kind == "choice":
            return f"one of {list(self.values)}"
        return f"{self.kind}({self.a}, {self.b})"


def _number(where: str, v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise ConfigError(f"{where}: expected a finite number, got {v!r}")
    return float(v)


def _check_range(where: str, v: float, lo: float, hi: float) -> None:
    if not lo <= v <= hi:
        raise ConfigError(f"{where}: {v:g} is outside the allowed range {lo:g}..{hi:g}")


def parse_dist(where: str, raw: Any, lo: float, hi: float, is_law: bool = False) -> Dist:
    if is_law:
        values = tuple(raw["choice"]) if isinstance(raw, dict) and "choice" in raw else (raw,)
        if isinstance(raw, dict) and set(raw) != {"choice"}:
            raise ConfigError(f"{where}: a law is a name or {{choice = [...]}}")
        bad = [v for v in values if v not in BATCH_LAWS]
        if bad or not values:
            raise ConfigError(f"{where}: unknown law {bad[0] if bad else '(empty choice)'!r}; "
                              f"expected one of the batch simulator's laws {list(BATCH_LAWS)}")
        return Dist("choice", values=values) if len(values) > 1 else Dist("const", values[0])
    if not isinstance(raw, dict):
        v = _number(where, raw)
        _check_range(where, v, lo, hi)
        return Dist("const", v)
    if "choice" in raw:
        if set(raw) != {"choice"} or not isinstance(raw["choice"], list) or not raw["choice"]:
            raise ConfigError(f"{where}: expected {{choice = [v1, v2, ...]}} (non-empty)")
        vals = tuple(_number(where, v) for v in raw["choice"])
        for v in vals:
            _check_range(where, v, lo, hi)
        return Dist("choice", values=vals)
    kind = raw.get("dist")
    keys = {"uniform": ("low", "high"), "loguniform": ("low", "high"), "normal": ("mean", "sd")}
    if kind not in keys:
        raise ConfigError(f"{where}: dist = {kind!r}; expected one of {list(keys)} or a choice")
    need = keys[kind]
    if set(raw) != {"dist", *need}:
        raise ConfigError(f"{where}: {kind} takes exactly {' and '.join(need)}")
    a, b = _number(f"{where}.{need[0]}", raw[need[0]]), _number(f"{where}.{need[1]}", raw[need[1]])
    if kind == "normal":
        if b < 0:
            raise ConfigError(f"{where}: sd must be >= 0")
        _check_range(f"{where}.mean", a, lo, hi)
    else:
        if not a < b:
            raise ConfigError(f"{where}: low must be < high (got {a:g}, {b:g})")
        if kind == "loguniform" and a <= 0:
            raise ConfigError(f"{where}: loguniform needs low > 0")
        _check_range(f"{where}.low", a, lo, hi)
        _check_range(f"{where}.high", b, lo, hi)
    return Dist(kind, a, b)


@dataclass(frozen=True)
class Spec:
    name: str
    seed: int
    n: int
    duration_s: float
    plant_model: str
    measurement: str
    failure_threshold_percent: float
    chunk_size: int
    dists: tuple[tuple[str, str, Dist], ...]  # (section, key, distribution), canonical order
    source: str = ""

    def draw(self, index: int) -> dict[str, Any]:
        """The drawn parameters of scenario ``index`` as flat "section.key" -> value."""
        if not 0 <= index < self.n:
            raise ConfigError(f"scenario index {index} is outside 0..{self.n - 1}")
        rng = np.random.default_rng([self.seed, index])
        out: dict[str, Any] = {}
        for section, key, dist in self.dists:
            lo, hi, _ = PARAMETERS[section][key]
            v = dist.draw(rng, lo, hi)
            out[f"{section}.{key}"] = int(round(v)) if (section, key) in INTEGER else v
        seeds = rng.integers(1, 2**31, size=3)
        out["seed.plant"], out["seed.current"], out["seed.bus"] = (int(s) for s in seeds)
        return out

    def case(self, index: int) -> Case:
        return case_of(self, self.draw(index))

    def varying(self) -> list[str]:
        return [f"{s}.{k}" for s, k, d in self.dists if d.varies]


def case_of(spec: Spec, p: dict[str, Any]) -> Case:
    base = ControllerConfig()
    law = scaled_gains(base.law, p["law.law"], p["law.gain_scale"])
    law = replace(law, lam=(p["law.lam"], p["law.lam"]))
    ctrl = replace(base, law=law, nominal=ArmParams(coulomb_smoothing=NOMINAL_SMOOTHING),
                   trajectory=Trajectory(p["trajectory.amplitude1"], p["trajectory.amplitude2"],
                                         p["trajectory.period"]))
    factors = {k.split(".", 1)[1]: v for k, v in p.items() if k.startswith("plant.")}
    current = CurrentConfig(speed=p["current.speed"], direction_deg=p["current.direction_deg"],
                            gm_sigma=p["current.gm_sigma"], gm_tau=p["current.gm_tau"],
                            seed=p["seed.current"])
    plant = PlantConfig(model=spec.plant_model,  # type: ignore[arg-type]
                        arm=ArmParams().scaled(**factors),
                        encoder_noise_counts=p["encoder.noise_counts"], current=current,
                        seed=p["seed.plant"])
    return Case(ctrl, plant, spec.measurement,  # type: ignore[arg-type]
                1 << p["encoder.bits"], p["bus.drop_rate"], p["seed.bus"])


def parse_spec(data: dict[str, Any], source: str = "<spec>") -> Spec:
    top = data.get("campaign", {})
    if not isinstance(top, dict):
        raise ConfigError(f"{source}: [campaign] must be a table")
    for section in data:
        if section != "campaign" and section not in PARAMETERS:
            raise ConfigError(f"{source}: unknown section [{section}]; expected [campaign] or "
                              f"one of {['[' + s + ']' for s in PARAMETERS]}")
    for key in top:
        if key not in TOP:
            raise ConfigError(f"{source}: [campaign] unknown key {key!r}; expected {list(TOP)}")
    cfg = {**TOP, **top}
    for key in ("seed", "n", "chunk_size"):
        if isinstance(cfg[key], bool) or not isinstance(cfg[key], int):
            raise ConfigError(f"{source}: [campaign] {key} must be an integer")
    for key, allowed in TOP_BOUNDS.items():
        if not allowed.contains(cfg[key]):
            raise ConfigError(f"{source}: [campaign] {key} = {shown(cfg[key])}: expected "
                              f"{allowed.describe()}")
    if not isinstance(cfg["name"], str) or not re.fullmatch(r"[A-Za-z0-9._-]{1,100}",
                                                             cfg["name"]) \
            or cfg["name"] in (".", ".."):
        raise ConfigError(f"{source}: [campaign] name = {shown(cfg['name'])}: expected a "
                          "folder name (letters, digits, . _ -; it names the output folder)")
    duration = _number(f"{source}: [campaign] duration_s", cfg["duration_s"])
    if cfg["plant_model"] not in MODELS:
        raise ConfigError(f"{source}: [campaign] plant_model must be one of {list(MODELS)}")
    if cfg["measurement"] not in ("encoder", "ideal"):
        raise ConfigError(f"{source}: [campaign] measurement must be 'encoder' or 'ideal'")
    threshold = _number(f"{source}: [campaign] failure_threshold_percent",
                        cfg["failure_threshold_percent"])
    dists = []
    for section, params in PARAMETERS.items():
        given = data.get(section, {})
        if not isinstance(given, dict):
            raise ConfigError(f"{source}: [{section}] must be a table")
        for key in given:
            if key not in params:
                raise ConfigError(f"{source}: [{section}] unknown parameter {key!r}; expected "
                                  f"one of {list(params)}")
        for key, (lo, hi, default) in params.items():
            where = f"{source}: [{section}] {key}"
            dists.append((section, key, parse_dist(where, given.get(key, default), lo, hi,
                                                   is_law=(section, key) == ("law", "law"))))
    spec = Spec(str(cfg["name"]), cfg["seed"], cfg["n"], duration, cfg["plant_model"],
                cfg["measurement"], threshold, cfg["chunk_size"], tuple(dists), source)
    try:  # the dataclasses' own checks on one draw (ranges above keep every draw valid)
        spec.case(0)
    except ValueError as exc:
        raise ConfigError(f"{source}: scenario 0 is not valid: {exc}") from None
    return spec


def load_spec(path: str | Path) -> Spec:
    return parse_spec(load_toml(path), str(path))
