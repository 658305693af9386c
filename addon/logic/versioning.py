# SPDX-License-Identifier: GPL-3.0-or-later
"""Saved settings that survive renames: the add-on's data version and the steps that bring settings
saved by an older version up to it (the idea of Cycles' ``version_update.py``).

Blender stores a PropertyGroup's values in the file under the property's name. Renaming a property
in the add-on would silently reset it in every saved .blend (the old value is still in the file, under
a name nothing reads). Each rename or change of meaning is therefore a :class:`Step` here, and
``addon/versioning.py`` runs :func:`upgrade` on every scene, volume and object of a file as it loads,
then stamps the settings with :data:`VERSION` as the file is saved.

Settings are seen here as a mapping of their stored values (Blender's ID properties: an enum is
stored as its item's number), so the rules run and are tested without Blender.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, MutableMapping

# The data version this add-on writes. Raise it with each Step, to that Step's version.
VERSION = 3

# Where each kind of settings lives in Blender (what the steps' `owner` names).
OWNERS = ("scene", "volume", "object")

# The stored version's key in each settings group (a hidden IntProperty of the same name).
VERSION_KEY = "data_version"


@dataclass(frozen=True)
class Step:
    """What changed at `version` in the settings of `owner`: `renames` maps an old property name to
    its new one; `convert` (optional) maps the stored value of a renamed property to the new
    property's stored value (for a change of units or of enum items); `kept` maps a property whose
    default changed to the stored value of its old default, which settings saved before (that store
    anything) keep where they left it unset: Blender stores no value for a property never set, and
    the file would otherwise open with the new default."""
    version: int
    owner: str
    renames: dict = field(default_factory=dict)
    convert: dict = field(default_factory=dict)   # new name -> callable(old stored value) -> new stored value
    kept: dict = field(default_factory=dict)      # name -> stored value of its default before this version

    def __post_init__(self):
        if self.owner not in OWNERS:
            raise ValueError(f"versioning step {self.version}: owner must be one of {OWNERS}, got {self.owner!r}")
        unknown = set(self.convert) - set(self.renames.values())
        if unknown:
            raise ValueError(f"versioning step {self.version}: conversions for {sorted(unknown)} that no rename makes")


# Version 1 is the first versioned data (files saved before it, data version 0, hold its names).
STEPS: list = [
    # 2: the scene's extinction_scale is density, the name its panel always showed.
    Step(2, "scene", {"extinction_scale": "density"}),
    # 3: volumes are lit by the scene's lights by default (grey lit smoke); scenes saved before keep their
    # own glow (volume_light's first item, EMISSION, stored as 0).
    Step(3, "scene", kept={"volume_light": 0}),
]


def stored_version(settings: MutableMapping) -> int:
    """The data version settings were saved with (0: before versioning, or never saved)."""
    value = settings.get(VERSION_KEY, 0)
    return int(value) if isinstance(value, (int, float)) else 0


def upgrade(owner: str, settings: MutableMapping, steps=None, version: int | None = None) -> list:
    """Brings `settings` (the stored values of one scene's, volume's or object's group) from the
    version they were saved with up to `version` (default :data:`VERSION`) by the `steps` (default
    :data:`STEPS`) in order, and returns what it did, one line per change. A value already stored
    under a new name wins over the old one (the file was written by a version that had both), and
    the old one is dropped. Settings saved by a newer add-on are left alone (the returned line says
    so): their names may mean what this version does not know."""
    steps = STEPS if steps is None else steps
    version = VERSION if version is None else version
    saved = stored_version(settings)
    if saved > version:
        return [f"{owner} settings saved by a newer TetVol (data version {saved}, this one reads {version}): "
                "left as they are"]
    done = []
    for step in sorted(steps, key=lambda s: s.version):
        if step.owner != owner or not saved < step.version <= version:
            continue
        for old, new in step.renames.items():
            if old not in settings:
                continue
            value = settings[old]
            del settings[old]
            if new in settings:
                done.append(f"{owner}: dropped '{old}' (version {step.version} keeps '{new}', already set)")
                continue
            convert: Callable | None = step.convert.get(new)
            settings[new] = convert(value) if convert else value
            done.append(f"{owner}: '{old}' is now '{new}' (data version {step.version})")
        used = any(key != VERSION_KEY for key in settings.keys())
        for name, value in step.kept.items():
            if used and name not in settings:
                settings[name] = value
                done.append(f"{owner}: '{name}' keeps its default before data version {step.version}")
    return done


def stamp(settings: MutableMapping, version: int | None = None) -> None:
    """Marks settings as written by this version (on save)."""
    settings[VERSION_KEY] = VERSION if version is None else version
