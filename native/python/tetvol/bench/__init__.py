# SPDX-License-Identifier: GPL-3.0-or-later
"""Benchmarks and the float64 reference renderer they (and the tests) measure error against.

``python -m tetvol.bench --out docs`` writes the performance report; see its ``--help``.
"""
