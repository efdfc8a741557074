"""Shared fixtures of the onboard tests (the SITL stub helpers live in ``tests/sim``)."""

from __future__ import annotations
