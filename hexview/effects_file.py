"""Effects TOML: a list of physical effects with parameters (DESIGN.md §4 names and keys).

Written by ``hexview diagnose`` (the fitted augmented model) and read by the simulator
(``hexview simulate --effects``) and the viewer, so a diagnosed machine can be re-simulated::

    # hexview effects file
    [[effect]]
    name = "backlash"
    params = { L3 = 0.0021 }            # per-leg keys L1..L6, per-joint keys base3_dx ...
    uncertainty = { L3 = 0.0001 }       # optional, 1-sigma, same keys

    [[effect]]
    name = "compliance"
    params = { stiffness_N_per_um = 25.0 }
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["EFFECT_NAMES", "EffectSpec", "EffectsFileError", "load_effects", "save_effects"]

#: Effect names with a fixed meaning (DESIGN.md §4); others are allowed as extensions.
EFFECT_NAMES = (
    "leg_offset",
    "leg_scale",
    "joint_position",
    "compliance",
    "backlash",
    "servo_lag",
    "resonance",
    "thermal_drift",
    "joint_mount_tilt",
    "pivot_offset",
)


class EffectsFileError(ValueError):
    """An effects file is malformed; the message names the file, the effect and the key."""


@dataclass
class EffectSpec:
    """One effect: its DESIGN.md §4 name, parameters and optional 1-sigma uncertainties."""

    name: str
    params: dict[str, float]
    uncertainty: dict[str, float] = field(default_factory=dict)

    @property
    def legs(self) -> list[int]:
        """Legs (1..6) named by per-leg keys ``L<i>``."""
        return sorted(int(k[1:]) for k in self.params if k[:1] == "L" and k[1:].isdigit())


def load_effects(path: str | Path) -> list[EffectSpec]:
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except OSError as exc:
        raise EffectsFileError(f"{path}: cannot read effects file ({exc.strerror})") from None
    except tomllib.TOMLDecodeError as exc:
        raise EffectsFileError(f"{path}: not valid TOML: {exc}") from None
    effects = data.get("effect", [])
    if not isinstance(effects, list):
        raise EffectsFileError(f"{path}: 'effect' must be an array of tables ([[effect]])")
    out = []
    for k, e in enumerate(effects, start=1):
        where = f"{path}: effect {k}"
        if not isinstance(e, dict) or not isinstance(e.get("name"), str):
            raise EffectsFileError(f"{where}: missing 'name'")
        params = e.get("params", {})
        if not isinstance(params, dict):
            raise EffectsFileError(f"{where} ({e['name']}): 'params' must be a table")
        for key, v in {**params, **e.get("uncertainty", {})}.items():
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise EffectsFileError(f"{where} ({e['name']}): '{key}' must be a finite number")
        out.append(EffectSpec(e["name"], {k2: float(v) for k2, v in params.items()},
                              {k2: float(v) for k2, v in e.get("uncertainty", {}).items()}))
    return out


def save_effects(effects: Iterable[EffectSpec], path: str | Path, comment: str = "") -> Path:
    def table(d: dict[str, float]) -> str:
        return "{ " + ", ".join(f"{k} = {float(v)!r}" for k, v in d.items()) + " }"

    lines = ["# hexview effects file" + (f": {comment}" if comment else ""), ""]
    for e in effects:
        lines += ["[[effect]]", f'name = "{e.name}"', f"params = {table(e.params)}"]
        if e.uncertainty:
            lines.append(f"uncertainty = {table(e.uncertainty)}")
        lines.append("")
    path = Path(path)
    path.write_text("\n".join(lines))
    return path
