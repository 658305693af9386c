# SPDX-License-Identifier: GPL-3.0-or-later
"""What machine and software a benchmark ran on."""
from __future__ import annotations

import datetime
import os
import platform
import sys
from importlib import metadata


def cpu_model() -> str:
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as handle:
            for line in handle:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def cpu_flags() -> set:
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as handle:
            for line in handle:
                if line.startswith("flags"):
                    return set(line.split(":", 1)[1].split())
    except OSError:
        pass
    return set()


def memory_gib() -> float:
    try:
        with open("/proc/meminfo", encoding="utf-8") as handle:
            for line in handle:
                if line.startswith("MemTotal"):
                    return int(line.split()[1]) / 2**20
    except OSError:
        pass
    return float("nan")


def cpu_details() -> str:
    """Family, model and caches from /proc and /sys (virtual machines often hide the model name)."""
    fields = {}
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as handle:
            for line in handle:
                key, _, value = line.partition(":")
                key = key.strip()
                if key in ("cpu family", "model", "cpu MHz") and key not in fields:
                    fields[key] = value.strip()
                if not line.strip() and fields:
                    break
    except OSError:
        return ""
    caches = []
    base = "/sys/devices/system/cpu/cpu0/cache"
    try:
        for entry in sorted(os.listdir(base)):
            if not entry.startswith("index"):
                continue
            with open(f"{base}/{entry}/level") as lv, open(f"{base}/{entry}/type") as ty, \
                    open(f"{base}/{entry}/size") as sz:
                kind = ty.read().strip()
                if kind != "Instruction":
                    caches.append(f"L{lv.read().strip()} {sz.read().strip()}")
    except OSError:
        pass
    parts = []
    if "cpu family" in fields:
        parts.append(f"family {fields['cpu family']} model {fields.get('model', '?')}")
    if "cpu MHz" in fields:
        parts.append(f"{float(fields['cpu MHz']):.0f} MHz nominal")
    if caches:
        parts.append(", ".join(caches) + " per core" if len(caches) < 3 else ", ".join(caches))
    return "; ".join(parts)


def versions(packages=("tetvol", "numpy", "scipy", "vtk", "meshio", "OpenImageIO", "matplotlib")) -> dict:
    out = {"python": sys.version.split()[0]}
    for name in packages:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def describe() -> dict:
    flags = cpu_flags()
    return {
        "cpu": cpu_model(),
        "cpu_details": cpu_details(),
        "cores": os.cpu_count(),
        "memory_gib": round(memory_gib(), 1),
        "avx2": "avx2" in flags,
        "platform": platform.platform(),
        "date": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
        "versions": versions(),
    }
