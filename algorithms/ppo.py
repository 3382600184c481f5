"""PPO (clipped objective) with torchrl's building blocks, on batches collected by workers.

Each iteration asks for `num_envs` slots x (frames_per_batch / num_envs) steps of the current
Gaussian policy; workers run the MLP in numpy and return raw trajectories. The learner recomputes
log-probabilities and values itself, so collection and learning cannot drift apart. The details
that make PPO work on MuJoCo (CleanRL's ppo_continuous_action): observation normalization (a
snapshot per batch, clipped at +-10), reward scaling by the std of the discounted return (clipped
at +-10), advantage normalization per minibatch, learning-rate annealing, gradient clipping,
bootstrapping on truncation but not on termination, orthogonal init.
"""

from __future__ import annotations

import copy
import dataclasses
import time
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from tensordict.nn.distributions import AddStateIndependentNormalScale
from torchrl.modules import MLP, IndependentNormal, ProbabilisticActor, ValueOperator
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE

from algorithms.base import Collect, Collected, Policy, SlotStart
from algorithms.normalizer import ObsNormalizer
from algorithms.ppo_params import PpoParams

OBS_CLIP = 10.0
REWARD_CLIP = 10.0


def _orthogonal(module: torch.nn.Module, gain: float, generator: torch.Generator) -> None:
    for layer in module.modules():
        if isinstance(layer, torch.nn.Linear):
            torch.nn.init.orthogonal_(layer.weight, gain, generator=generator)
            torch.nn.init.zeros_(layer.bias)


class Ppo:
    def __init__(
        self, params: PpoParams, obs_dim: int, act_dim: int, hidden: list[int], seed: int, max_iterations: int | None
    ):
        self.params, self.obs_dim, self.act_dim = params, obs_dim, act_dim
        self.max_iterations = max_iterations
        torch_seed, self_seed = np.random.SeedSequence(seed).spawn(2)
        self.torch_rng = torch.Generator().manual_seed(int(torch_seed.generate_state(1)[0]))
        self.rng = np.random.default_rng(self_seed)

        mean_net = MLP(in_features=obs_dim, out_features=act_dim, num_cells=hidden, activation_class=torch.nn.Tanh)
        _orthogonal(mean_net, 2**0.5, self.torch_rng)
        torch.nn.init.orthogonal_(mean_net[-1].weight, 0.01, generator=self.torch_rng)
        self.mean_net = mean_net
        self.scale = AddStateIndependentNormalScale(act_dim, init_value=params.init_log_std)  # exp(log_std)
        self.actor = ProbabilisticActor(
            TensorDictModule(torch.nn.Sequential(self.mean_net, self.scale), ["observation"], ["loc", "scale"]),
            in_keys=["loc", "scale"],
            distribution_class=IndependentNormal,
            return_log_prob=True,
        )
        value_net = MLP(in_features=obs_dim, out_features=1, num_cells=hidden, activation_class=torch.nn.Tanh)
        _orthogonal(value_net, 2**0.5, self.torch_rng)
        torch.nn.init.orthogonal_(value_net[-1].weight, 1.0, generator=self.torch_rng)
        self.critic = ValueOperator(value_net, in_keys=["observation"])
        self.loss = ClipPPOLoss(
            self.actor,
            self.critic,
            clip_epsilon=params.clip_epsilon,
            entropy_coeff=params.entropy_coef,
            critic_coeff=params.value_coef,
            loss_critic_type="l2",
            normalize_advantage=True,
            functional=False,  # plain modules: no per-call parameter swapping, same maths
        )
        self.gae = GAE(gamma=params.gamma, lmbda=params.gae_lambda, value_network=self.critic, average_gae=False)
        self.optimizer = torch.optim.Adam(self.loss.parameters(), lr=params.lr, eps=1e-5, foreach=True)

        self.obs_norm = ObsNormalizer(obs_dim)
        self.return_norm = ObsNormalizer(1)  # std of the discounted return, for reward scaling
        self.discounted = np.zeros(params.num_envs)  # per slot, carried across batches
        self.slots = [SlotStart(False, np.zeros(0), np.zeros(obs_dim), 0, 0, 0.0) for _ in range(params.num_envs)]
        self.reset_seed = int(self.rng.integers(2**62))
        self.iteration = 0
        self.best_policy: Policy | None = None
        self.asked: list[Collect] = []
        self.collecting: Policy | None = None

    def log_std(self) -> np.ndarray:
        return self.scale.state_independent_scale.detach().numpy().astype(np.float64)

    def flat_params(self) -> np.ndarray:
        """The mean network's parameters in the numpy policy layout (weights0, bias0, ...)."""
        linears = [m for m in self.mean_net.modules() if isinstance(m, torch.nn.Linear)]
        return np.concatenate([t.detach().numpy().ravel() for m in linears for t in (m.weight, m.bias)]).astype(
            np.float64
        )

    def ask(self) -> list[Collect]:
        frames = self.params.frames_per_batch // self.params.num_envs
        noise_seed = int(self.rng.integers(2**62))
        self.collecting = self._policy(None)  # the policy this batch is collected with
        params, log_std = self.collecting.params, self.collecting.extras["log_std"]
        obs_mean, obs_std = self.collecting.obs_mean, self.collecting.obs_std
        self.asked = [
            Collect(slot, frames, params, log_std, obs_mean, obs_std, OBS_CLIP, self.reset_seed, noise_seed, start)
            for slot, start in enumerate(self.slots)
        ]
        return self.asked

    def _normalize(self, obs: np.ndarray) -> torch.Tensor:
        request = self.asked[0]
        return torch.from_numpy(np.clip((obs - request.obs_mean) / request.obs_std, -OBS_CLIP, OBS_CLIP)).float()

    def _scaled_rewards(self, rewards: np.ndarray, ended: np.ndarray) -> np.ndarray:
        """Rewards over the running std of the discounted return, reset at episode ends (CleanRL's
        NormalizeReward), one merge per step and slot in slot order."""
        scaled = np.empty_like(rewards)
        for t in range(rewards.shape[1]):
            self.discounted = self.discounted * self.params.gamma + rewards[:, t]
            for value in self.discounted:
                self.return_norm.merge(1, np.array([value]), np.zeros(1))
            scaled[:, t] = rewards[:, t] / np.sqrt(self.return_norm.m2[0] / self.return_norm.count + 1e-8)
            self.discounted = np.where(ended[:, t], 0.0, self.discounted)
        return np.clip(scaled, -REWARD_CLIP, REWARD_CLIP)

    def tell(self, results: list[Collected]) -> dict[str, Any]:
        started = time.perf_counter()
        p = self.params
        obs = np.stack([r.obs for r in results])  # (envs, T, obs_dim)
        next_obs = np.concatenate([obs[:, 1:], np.stack([r.end.obs for r in results])[:, None]], axis=1)
        for env, r in enumerate(results):
            next_obs[env, r.final_steps] = r.final_obs  # a step that ended an episode leads to its final obs
        terminated = np.stack([r.terminated for r in results])
        ended = terminated | np.stack([r.truncated for r in results])
        rewards = self._scaled_rewards(np.stack([r.rewards for r in results]), ended)
        batch = TensorDict(
            {
                "observation": self._normalize(obs),
                "action": torch.from_numpy(np.stack([r.actions for r in results])).float(),
                "next": {
                    "observation": self._normalize(next_obs),
                    "reward": torch.from_numpy(rewards).float()[..., None],
                    "terminated": torch.from_numpy(terminated)[..., None],
                    "done": torch.from_numpy(ended)[..., None],
                },
            },
            batch_size=obs.shape[:2],
        )
        with torch.no_grad():
            batch[self.loss.tensor_keys.sample_log_prob] = self.actor.get_dist(batch).log_prob(batch["action"])
            self.gae(batch)
        flat = batch.reshape(-1)

        if p.anneal_lr and self.max_iterations:
            for group in self.optimizer.param_groups:
                group["lr"] = p.lr * max(0.0, 1.0 - self.iteration / self.max_iterations)
        stats = {"loss_objective": [], "loss_critic": [], "loss_entropy": [], "kl_approx": [], "clip_fraction": []}
        for _ in range(p.epochs):
            order = torch.randperm(len(flat), generator=self.torch_rng)
            for start in range(0, len(flat) - p.minibatch_size + 1, p.minibatch_size):
                losses = self.loss(flat[order[start : start + p.minibatch_size]])
                total = losses["loss_objective"] + losses["loss_critic"] + losses["loss_entropy"]
                self.optimizer.zero_grad()
                total.backward()
                torch.nn.utils.clip_grad_norm_(self.loss.parameters(), p.max_grad_norm, foreach=True)
                self.optimizer.step()
                for key in stats:
                    stats[key].append(float(losses[key].detach()))
        with torch.no_grad():
            values = self.critic(flat.select("observation").clone())["state_value"].squeeze(-1)
            targets = flat["value_target"].squeeze(-1)
            explained = 1.0 - float(torch.var(targets - values) / torch.var(targets)) if torch.var(targets) > 0 else 0.0

        # The batch used the old normalizer snapshot; fold its observations in for the next one.
        seen = obs.reshape(-1, self.obs_dim)
        self.obs_norm.merge(len(seen), seen.mean(0), ((seen - seen.mean(0)) ** 2).sum(0))
        self.slots = [r.end for r in results]
        self.iteration += 1
        returns = np.concatenate([r.episode_returns for r in results])
        lengths = np.concatenate([r.episode_lengths for r in results])
        mean_return = float(returns.mean()) if len(returns) else None
        if mean_return is not None and (self.best_policy is None or mean_return > self.best_policy.mean_return):
            self.best_policy = dataclasses.replace(self.collecting, mean_return=mean_return)
        self.asked = []
        update_s = time.perf_counter() - started
        return {
            "episodes": len(returns),
            "env_steps": int(obs.shape[0] * obs.shape[1]),
            "best_return": None if self.best_policy is None else self.best_policy.mean_return,
            "mean_return": mean_return,
            "mean_length": float(lengths.mean()) if len(lengths) else None,
            "policy_loss": float(np.mean(stats["loss_objective"])),
            "value_loss": float(np.mean(stats["loss_critic"])),
            "entropy_loss": float(np.mean(stats["loss_entropy"])),
            "approx_kl": float(np.mean(stats["kl_approx"])),
            "clip_fraction": float(np.mean(stats["clip_fraction"])),
            "explained_variance": explained,
            "update_fps": obs.shape[0] * obs.shape[1] / update_s,
        }

    def policies(self) -> dict[str, Policy]:
        return {"latest": self._policy(None)} | ({} if self.best_policy is None else {"best": self.best_policy})

    def _policy(self, mean_return: float | None) -> Policy:
        """The current policy (the mean network, its log_std and normalizer), as collection runs it."""
        return Policy(
            self.flat_params(),
            self.obs_norm.mean.copy(),
            self.obs_norm.std(),
            mean_return,
            {"log_std": self.log_std(), "obs_clip": np.float64(OBS_CLIP)},
            copy.deepcopy({"mean_net": self.mean_net.state_dict(), "scale": self.scale.state_dict()}),
        )

    def state_dict(self) -> dict[str, Any]:
        return copy.deepcopy(
            {
                "loss": self.loss.state_dict(),
                "optimizer": self.optimizer.state_dict(),
                "torch_rng": self.torch_rng.get_state(),
                "rng": self.rng.bit_generator.state,
                "obs_norm": self.obs_norm.state_dict(),
                "return_norm": self.return_norm.state_dict(),
                "discounted": self.discounted,
                "slots": [dataclasses.asdict(slot) for slot in self.slots],
                "reset_seed": self.reset_seed,
                "iteration": self.iteration,
                "best_policy": None if self.best_policy is None else dataclasses.asdict(self.best_policy),
            }
        )

    def load_state_dict(self, state: dict[str, Any]) -> None:
        state = copy.deepcopy(state)
        self.loss.load_state_dict(state["loss"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.torch_rng.set_state(state["torch_rng"])
        self.rng.bit_generator.state = state["rng"]
        self.obs_norm.load_state_dict(state["obs_norm"])
        self.return_norm.load_state_dict(state["return_norm"])
        self.discounted = state["discounted"]
        self.slots = [SlotStart(**slot) for slot in state["slots"]]
        self.reset_seed, self.iteration = state["reset_seed"], state["iteration"]
        self.best_policy = None if state["best_policy"] is None else Policy(**state["best_policy"])
        self.asked = []
