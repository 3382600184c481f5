"""PPO's sweep-file params (defaults as CleanRL's ppo_continuous_action), apart from the learner
so that validating a sweep file does not import torch."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field, NonNegativeFloat, PositiveFloat, PositiveInt, model_validator


class PpoParams(BaseModel):
    model_config = ConfigDict(extra="forbid")
    frames_per_batch: PositiveInt = 2048
    num_envs: PositiveInt = 8
    minibatch_size: PositiveInt = 64
    epochs: PositiveInt = 10
    lr: PositiveFloat = 3e-4
    anneal_lr: bool = True
    gamma: float = Field(0.99, gt=0, le=1)
    gae_lambda: float = Field(0.95, ge=0, le=1)
    clip_epsilon: PositiveFloat = 0.2
    entropy_coef: NonNegativeFloat = 0.0
    value_coef: NonNegativeFloat = 0.5
    max_grad_norm: PositiveFloat = 0.5
    init_log_std: float = 0.0

    @model_validator(mode="after")
    def _divisible(self) -> PpoParams:
        if self.frames_per_batch % self.num_envs:
            raise ValueError(
                f"frames_per_batch ({self.frames_per_batch}) must be a multiple of num_envs ({self.num_envs})"
            )
        if self.minibatch_size > self.frames_per_batch:
            raise ValueError("minibatch_size must not exceed frames_per_batch")
        return self
