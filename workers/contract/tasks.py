"""The tasks jobs name: a gymnasium MuJoCo v5 environment by its id, or a tracking task (a character
imitating a clip) given whole as an ImitateSpec (workers/contract/motion.py)."""

from __future__ import annotations

from workers.contract.motion import ImitateSpec

TaskSpec = str | ImitateSpec
