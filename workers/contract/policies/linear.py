"""A linear policy: a = clip(W @ normalize(obs) + b)."""

from __future__ import annotations

from typing import Literal

from workers.contract.policies.base import PolicySpecBase, PolicyType
from workers.contract.policies.dense import dense_actor, dense_layout


class LinearPolicy(PolicySpecBase):
    """a = clip(W @ normalize(obs) + b)"""

    type: Literal["linear"] = "linear"


POLICY = PolicyType(
    spec=LinearPolicy,
    layout=lambda spec, obs_dim, act_dim: dense_layout([obs_dim, act_dim]),
    actor=dense_actor,
)
