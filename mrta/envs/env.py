"""``MultiRobotEnv``: the batched world as a TorchRL ``EnvBase`` with multi-agent keys.

Batch size ``[B]``, agent dimension ``R`` (the robot slots). Per-agent entries live under
``"agents"``; ``done``/``terminated``/``truncated`` exist at the root (the episode) and per agent
(a robot that parked on a goal is done while the others drive on). Because the root carries
``done`` and ``terminated``, TorchRL resets an environment only when its episode is over.

Actions are two categorical indices per robot, ``("agents", "action", "linear")`` and
``("agents", "action", "angular")``, each in ``[0, bins)`` and mapped to velocities by
``bin_speeds``. ``("agents", "collision_cause")`` says what a colliding robot touched (a code
into ``CONTACT_CAUSES``) and ``("agents", "collision_struck")`` whether it was hit while
standing or moving away rather than driving into it; ``("agents", "episode_collision_cause")``
holds what each robot first hit since its episode started (0: nothing), the one per-robot
collision breakdown of training statistics and evaluation. At the root, ``success`` says the episode
was won and ``episode_collision`` that some robot collided since it started (the one collision
definition of training statistics, the curriculum and evaluation).
"""

from __future__ import annotations

from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.envs import EnvBase

from mrta.envs.actions import commands
from mrta.envs.geometry import circle_sdf
from mrta.envs.layers import SafetyLayers
from mrta.envs.matching import assignment_one_hot
from mrta.envs.observation import Observer, tracked_movers
from mrta.envs.rewards import EVENT_TERMS, RewardFunction, RewardInputs
from mrta.envs.scenario import ScenarioSpec, load_scenario
from mrta.envs.sim import World
from mrta.envs.specs import env_specs
from mrta.envs.stage_table import StageTable
from mrta.envs.state import STATE_FIELDS

SNAPSHOT = ("robot_pos", "robot_yaw", "robot_cmd", "robot_active", "robot_done", "goal_pos", "goal_active", "goal_owner",
            "circ_pos", "circ_r", "circ_active", "box_pos", "box_half", "box_yaw", "box_active",
            "mov_pos", "mov_vel", "mov_r", "mov_active", "arena_size", "time", "tolerance")
"""The ``STATE_FIELDS`` that ``MultiRobotEnv.snapshot`` returns (with ``robot_radius``)."""


class MultiRobotEnv(EnvBase):
    """Multi-robot task allocation and navigation, ``B`` arenas stepped together.

    Args:
        spec: the scenario (see ``mrta.envs.scenario``); it fixes the slots and shapes.
        num_envs: batch size ``B``.
        device: where every state tensor lives.
    """

    batch_locked = True

    def __init__(self, spec: ScenarioSpec, *, num_envs: int = 1, device: torch.device | str = "cpu") -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        if torch.device(device).type == "cuda" and not torch.cuda.is_available():
            raise ValueError(f"device {str(device)!r}: this torch sees no CUDA device")
        super().__init__(batch_size=torch.Size([num_envs]), device=device)
        self.spec = spec
        self.world = World(spec, num_envs, self.device)
        w = self.world
        slots = {"static_obstacles.circles": w.C, "static_obstacles.boxes": w.S, "moving_obstacles.count": w.M}
        self.stages = StageTable(spec, slots, w.generator, self.device)
        """The stage each arena's next reset draws (``set_stage``)."""
        self.observer = Observer(spec, num_envs, self.device)
        self.rewards = RewardFunction(spec.reward, num_envs, self.device)
        self.layers = SafetyLayers(spec, num_envs, self.device)
        """The safety layers under the policy (``robots.*``; each off unless set)."""
        self.R, self.G = spec.robots.slots, spec.goals.slots
        specs = env_specs(spec, num_envs, self._term_names, self.device)
        self.observation_spec, self.action_spec = specs.observation, specs.action
        self.reward_spec, self.done_spec = specs.reward, specs.done
        self._check_spawnable()

    def _check_spawnable(self) -> None:
        """Spawn once now, so an arena too crowded for the scenario fails at construction."""
        every = torch.ones(self.batch_size, dtype=torch.bool, device=self.device)
        self.world.reset(every, self.stages.draw(self.batch_size[0]), self.stages.specs)
        self.world.has_layout.zero_()

    # -- the stage interface used by the curriculum -------------------------------------------
    def set_stage(
        self,
        stage: ScenarioSpec | dict[str, Any],
        stage_id: int = 0,
        *,
        replay: dict[int, ScenarioSpec | dict[str, Any]] | None = None,
        replay_fraction: float = 0.0,
    ) -> None:
        """Scenario parameters (a spec, or overrides of this env's spec) for every arena's next reset.

        Slots, lidar, observation layout and reward-term parameters are fixed for the run; the
        rest (active robots and goals, obstacle counts, sizes and speeds, arena size, T_max,
        collision rule, reward weights) may change. ``stage_id`` is reported in every step.
        ``replay`` maps earlier stage ids to their parameters: a reset draws one of them with
        probability ``replay_fraction`` (and reports its id). Plain dicts cross process
        boundaries, so this is what ``collector.map_fn`` sends to worker environments.
        """
        def resolve(s: ScenarioSpec | dict[str, Any]) -> ScenarioSpec:
            return s if isinstance(s, ScenarioSpec) else load_scenario(self.spec, **s)

        stages = {int(stage_id): resolve(stage), **{int(k): resolve(v) for k, v in (replay or {}).items()}}
        weights = {sid: self.rewards.stage_weights(spec.reward) for sid, spec in stages.items()}
        main = stages.pop(int(stage_id))
        self.stages.set(main, stage_id, replay=stages, replay_fraction=replay_fraction)
        self.rewards.set_stages({sid: weights[sid] for sid in self.stages.specs})

    @property
    def stage(self) -> int:
        """The id of the stage the next reset will use."""
        return self.stages.pending_id

    @property
    def stage_spec(self) -> ScenarioSpec:
        """The scenario of the stage the next reset will use (``stage``'s)."""
        return self.stages.pending

    def seed_spawner(self, seed: int) -> None:
        """Seed the generator the next resets spawn from, keeping the layouts the arenas hold
        (``set_seed`` also makes the next reset draw new ones)."""
        self.world.generator.manual_seed(int(seed))

    # -- EnvBase -------------------------------------------------------------------------------
    def _set_seed(self, seed: int | None) -> None:
        if seed is None:
            seed = int(torch.empty((), dtype=torch.int64).random_().item())
        self.seed_spawner(seed)
        self.world.has_layout.zero_()  # the next reset draws new layouts: a seed fixes the episodes it starts

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        w = self.world
        if tensordict is not None and "_reset" in tensordict.keys():
            mask = tensordict.get("_reset").view(-1).to(self.device)
        else:
            mask = torch.ones(self.batch_size, dtype=torch.bool, device=self.device)
        w.reset(mask, self.stages.draw(int(mask.sum())), self.stages.specs)
        idx = mask.nonzero().squeeze(-1)
        if idx.numel():
            self.rewards.reset(idx, w.stage_id[idx])
            self._restart_observation(idx)
        false = torch.zeros(*self.batch_size, 1, dtype=torch.bool, device=self.device)
        agent_done = ~w.robot_active.unsqueeze(-1)
        out = self._observation()
        out.update({"done": false, "terminated": false, "truncated": false.clone()})
        out["agents"].update({"done": agent_done, "terminated": agent_done.clone(), "truncated": torch.zeros_like(agent_done)})
        out["agents", "collision"] = torch.zeros_like(agent_done)
        out["agents", "collision_cause"] = torch.zeros(*self.batch_size, self.R, 1, dtype=torch.int64, device=self.device)
        out["agents", "collision_struck"] = torch.zeros_like(agent_done)
        out["agents", "reached_goal"] = torch.zeros_like(agent_done)
        out["agents", "at_claimed_goal"] = torch.zeros_like(agent_done)
        out["agents", "reward_terms"] = {n: torch.zeros(*self.batch_size, self.R, 1, device=self.device) for n in self._term_names}
        return out

    def _restart_observation(self, idx: torch.Tensor) -> None:
        w = self.world
        dist, bearing = self.observer.polar(w.robot_pos[idx], w.robot_yaw[idx], w.goal_pos[idx])
        valid = w.robot_active[idx].unsqueeze(-1) & w.goal_active[idx].unsqueeze(1)
        lidar = self._sense(w.lidar(idx), w.robot_active[idx])
        self.observer.reset(idx, dist, bearing, lidar, valid)
        self.layers.reset(idx, w.robot_pos[idx])

    def refresh(self) -> TensorDictBase:
        """Restart every arena's observation history (and initial distances) from the world's
        current state and return the observation, as a reset would. For scripted situations:
        edit ``env.world`` tensors (poses, obstacles, goals) after a reset, then call this."""
        self.world.sync()
        self._restart_observation(torch.arange(self.batch_size[0], device=self.device))
        return self._observation()

    def snapshot(self) -> dict[str, torch.Tensor]:
        """World state for evaluation and pictures (copies, ``[B, ...]``): robot poses and the
        commands actually applied, goals and their owners, obstacles. Not an observation: no
        policy should read it."""
        state = self.world.state
        out = {n: getattr(getattr(state, group), field).clone() for n, (group, field) in STATE_FIELDS.items()
               if n in SNAPSHOT}
        out["robot_radius"] = torch.tensor(self.spec.robots.radius)
        return out

    def render(self, env_index: int = 0, *, size: int = 400, lidar: bool = False):
        """``[size, size, 3]`` uint8 RGB picture of arena ``env_index`` (numpy), for videos and GIFs."""
        from mrta.envs.render import draw

        snap = {k: v.cpu().numpy() for k, v in self.snapshot().items()}
        ranges = self.world.lidar(torch.tensor([env_index], device=self.device))[0].cpu().numpy() if lidar else None
        return draw(snap, env_index, size=size, lidar=ranges)

    def backend_picture(self, env_index: int = 0):
        """The backend's own drawing of arena ``env_index`` (matplotlib axes; pymunk: its space),
        None for a backend that has none (torch)."""
        return self.world.backend.picture(env_index)

    @property
    def _term_names(self) -> list[str]:
        return [*self.rewards.names, *EVENT_TERMS]

    def _sense(self, ranges: torch.Tensor, robot_active: torch.Tensor) -> torch.Tensor:
        """Readings with the configured Gaussian noise, still within the sensor's range."""
        lid = self.spec.lidar
        if lid.noise_std == 0:
            return ranges
        noise = lid.noise_std * torch.randn(ranges.shape, generator=self.world.generator, device=self.device)
        return torch.where(robot_active.unsqueeze(-1), (ranges + noise).clamp(lid.range_min, lid.range_max), 0.0)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        w = self.world
        v, omega = commands(tensordict, self.spec, (*self.batch_size, self.R), self.device)
        v, omega = self.layers(v, omega, w, self.observer)
        ev = w.step(v, omega)
        dist, bearing = self.observer.polar(w.robot_pos, w.robot_yaw, w.goal_pos)
        valid = w.robot_active.unsqueeze(-1) & w.goal_active.unsqueeze(1)
        lidar = self._sense(w.lidar(), w.robot_active)
        prev_dist = self.observer.state.dist
        self.observer.step(dist, bearing, lidar, valid)

        claimable = w.goal_active & (w.goal_owner < 0)
        masked = torch.where(claimable.unsqueeze(1), dist, torch.inf)
        inputs = RewardInputs(
            dist=dist, bearing=bearing, dist0=self.observer.state.dist0, prev_dist=prev_dist,
            target=masked.argmin(-1), has_target=claimable.any(-1, keepdim=True).expand(-1, self.R),
            lidar_min=lidar.amin(-1), robot_active=w.robot_active, time=w.time, t_max=w.t_max,
            control_period=self.spec.episode.control_period, claimable=claimable, goal_owner=w.goal_owner,
            driving=w.robot_active & ~w.robot_done, mover_gap=self._mover_gap(),
        )
        reward, parts = self.rewards(inputs, ev.acting, ev.collided, ev.claimed, ev.occupied)

        term = ev.terminated.unsqueeze(-1)
        trunc = ev.truncated.unsqueeze(-1)
        a_term = (w.robot_done | ~w.robot_active).unsqueeze(-1) | term.unsqueeze(1)
        a_trunc = trunc.unsqueeze(1) & ~a_term
        out = self._observation()
        out.update({"done": term | trunc, "terminated": term, "truncated": trunc})
        out["agents"].update({
            "reward": reward.unsqueeze(-1),
            "done": a_term | a_trunc, "terminated": a_term, "truncated": a_trunc,
            "collision": ev.collided.unsqueeze(-1),
            "collision_cause": ev.cause.unsqueeze(-1),
            "collision_struck": ev.struck.unsqueeze(-1),
            "reached_goal": ev.claimed.unsqueeze(-1),
            "at_claimed_goal": (ev.occupied & ev.acting).unsqueeze(-1),
        })
        out["agents", "reward_terms"] = {k: v.unsqueeze(-1) for k, v in parts.items()}
        return out

    def _mover_gap(self) -> torch.Tensor:
        """``[B, R]`` surface-to-surface distance from each robot to its nearest active mover."""
        w = self.world
        gap = circle_sdf(w.robot_pos, w.mov_pos, w.mov_r)[0] - self.spec.robots.radius
        if gap.shape[2] == 0:  # no mover slots
            return gap.new_full(gap.shape[:2], torch.inf)
        return torch.where(w.mov_active.unsqueeze(1), gap, torch.inf).amin(-1)

    def _observation(self) -> TensorDict:
        """Observation entries of every arena, from the observer's buffers and the world."""
        w, o = self.world, self.observer
        B, R = self.batch_size[0], self.R
        others, other_mask = o.others(w.robot_active)
        goal_mask = w.goal_active.unsqueeze(1) & w.robot_active.unsqueeze(-1)
        if self.spec.observation.hide_claimed:
            mine = w.goal_owner.unsqueeze(1) == torch.arange(R, device=self.device).view(1, R, 1)
            goal_mask = goal_mask & ((w.goal_owner < 0).unsqueeze(1) | mine)
        obs = {
            "goals": o.state.goals,
            "others": others,
            "lidar": o.state.scan,
            "time": (w.time.view(B, 1, 1) * w.robot_active.unsqueeze(-1)).expand(B, R, 1),
            "goal_mask": goal_mask,
            "other_mask": other_mask,
        }
        if self.spec.observation.claimed_flags:
            obs["goal_claimed"] = ((w.goal_owner >= 0).unsqueeze(1) & goal_mask).float()
        if self.spec.observation.movers:
            obs["movers"], obs["mover_mask"] = tracked_movers(
                w.robot_pos, w.robot_yaw, w.robot_active, w.mov_pos, w.mov_vel, w.mov_r, w.mov_active,
                self.spec.observation.movers, self.spec.lidar.range_max)
        if self.spec.observation.assignment:
            obs["goal_assigned"] = assignment_one_hot(
                self.observer.state.dist, w.robot_active & ~w.robot_done, w.goal_active & (w.goal_owner < 0))
        owner = w.goal_owner.unsqueeze(1) == torch.arange(R, device=self.device).view(1, R, 1)  # [B, R, G]
        claimed_goal = torch.where(owner.any(-1), owner.float().argmax(-1), -1)
        agents = TensorDict(
            {
                "observation": TensorDict(obs, batch_size=(B, R)),
                "active": (w.robot_active & ~w.robot_done).unsqueeze(-1),
                "slot_active": w.robot_active.unsqueeze(-1),
                "claimed_goal": claimed_goal.unsqueeze(-1),
                "episode_collision_cause": w.robot_cause.unsqueeze(-1),
            },
            batch_size=(B, R),
        )
        return TensorDict(
            {"agents": agents, "success": w.last_success.unsqueeze(-1),
             "episode_collision": w.episode_collision.unsqueeze(-1), "stage_id": w.stage_id.unsqueeze(-1)},
            batch_size=(B,),
            device=self.device,
        )


def make_env(scenario: str | dict[str, Any] | ScenarioSpec = "full", num_envs: int = 1, device: torch.device | str = "cpu", **overrides: Any) -> MultiRobotEnv:
    """The TorchRL environment for a scenario name under ``configs/scenarios/``, a YAML path or a dict.

    ``overrides`` are ``section={...}`` dicts or ``**{"section.key": value}`` pairs, e.g.
    ``make_env("full", num_envs=64, robots={"count": 2}, **{"lidar.noise_std": 0.01})``.
    """
    return MultiRobotEnv(load_scenario(scenario, **overrides), num_envs=num_envs, device=device)
