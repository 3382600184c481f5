"""A multilayer perceptron of tanh units."""

from __future__ import annotations

from typing import Literal

from pydantic import Field, PositiveInt

from workers.contract.policies.base import PolicySpecBase, PolicyType
from workers.contract.policies.dense import dense_actor, dense_layout


class MlpPolicy(PolicySpecBase):
    """a = clip(W_k @ tanh(... tanh(W_0 @ normalize(obs) + b_0) ...) + b_k), clipped to the action bounds"""

    type: Literal["mlp"] = "mlp"
    hidden: list[PositiveInt] = Field(default_factory=lambda: [64, 64], min_length=1, max_length=8)
    # The coordinator reads it (orchestrator/initial.py) and hands the policy to the algorithm; jobs,
    # checkpoints' configs and trial folders do not carry it.
    init: str | None = Field(
        None,
        min_length=1,
        max_length=1000,
        exclude=True,
        description="a trial folder whose best policy of these layers this one starts from (dagger's student)",
    )


POLICY = PolicyType(
    spec=MlpPolicy,
    layout=lambda spec, obs_dim, act_dim: dense_layout([obs_dim, *spec.hidden, act_dim]),
    actor=dense_actor,
)
