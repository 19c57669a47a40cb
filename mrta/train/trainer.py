"""PPO for the multi-robot policy: collect, GAE over the agent entries, minibatch updates.

The whole algorithm is ``Trainer.run``: per iteration, collect a batch of ``[arenas, T]``
environment steps with ``R`` robots each; compute GAE per robot (``("agents", ...)`` keys,
per-robot ``done``/``terminated``, so a robot that parked on a goal stops bootstrapping);
keep only the agent-steps where the robot was acting (inactive slots and parked robots never
reach the loss; an ``H``-frame observation is stacked per minibatch from the single frames the
environments emit, ``mrta.train.history``; a recurrent core replays each robot's steps as a
sequence instead); run ``epochs`` passes of shuffled minibatches through the configured loss,
summing every ``loss*`` output; clip gradients, step Adam and the learning-rate schedule;
push the new weights to the collector; log and checkpoint.
"""

from __future__ import annotations

import copy
import signal
import threading
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import set_composite_lp_aggregate
from torchrl.objectives.value import GAE

from mrta.collectors import EnvFactory, batches, make_collector, push_stage
from mrta.collectors.ray import WorkerDied
from mrta.config import ConfigError, first_line, merge, to_dict
from mrta.curriculum import CurriculumScheduler, EpisodeOutcomes, load_curriculum
from mrta.envs import load_scenario, make_env
from mrta.host import StealMeter
from mrta.models import ObservationShapes, make_actor_critic
from mrta.models.keys import HIDDEN, IS_INIT, MEMORY, NEXT_STATE, STATE
from mrta.models.policy import (
    encoder_operator_of,
    loss_value_head,
    recurrent_core_of,
    set_precision,
    warm_start,
)
from mrta.train.checkpoint import CheckpointError, CheckpointManager, RunLock, load, restore
from mrta.train.config import TrainConfig, collector_backend, config_to_yaml, env_overrides
from mrta.train.history import FrameHistory, stacked_policy
from mrta.train.logging import MetricLogger
from mrta.train.losses import AGENT_KEYS, make_loss
from mrta.train.streams import RandomStreams


class TrainingDiverged(RuntimeError):
    """A loss or a parameter became NaN or infinite."""


@dataclass
class Counters:
    frames: int = 0
    """Environment steps collected (each holds every robot)."""
    agent_steps: int = 0
    """Acting agent-steps trained on."""
    iterations: int = 0
    updates: int = 0
    """Optimizer steps."""
    best_success: float = -1.0
    next_validation: int = 0
    """Frames at which the next validation runs."""


def episode_stats(data: TensorDictBase, outcomes: EpisodeOutcomes) -> dict[str, float]:
    """Outcomes of the episodes that ended in this batch (``outcomes``, the curriculum's own:
    ``episode_reward`` is its ``mean_reward`` measure), and the mean of each reward term."""
    out: dict[str, float] = {}
    if n := len(outcomes):
        out["episodes"] = n
        for name in ("success_rate", "collision_rate", "timeout_rate"):
            out[name] = float(outcomes.measure(name).mean())
        out["episode_reward"] = float(outcomes.measure("mean_reward").mean())
        for name, hit in outcomes.collision_by_cause().items():
            out[f"collision_rate/{name}"] = float(hit.mean())
        for r, value in outcomes.robot_mean_reward().items():
            out[f"episode_reward/robot_{r}"] = value
    nxt = data["next"]
    acting = data["agents", "active"].squeeze(-1)
    terms = nxt["agents", "reward_terms"]
    for name in terms.keys():
        out[f"reward_terms/{name}"] = float(terms[name].squeeze(-1)[acting].mean()) if acting.any() else 0.0
    return out


PER_HEAD_LOG_PROBS = set_composite_lp_aggregate(False)
"""Scopes building the model, collection, the loss and validation to one log-prob per action
head (what the loss and the policy's out_keys expect), whatever the rest of the process has set."""


def minibatches(n: int, size: int, *, device: torch.device | str = "cpu") -> tuple[torch.Tensor, ...]:
    """One epoch's minibatches over ``n`` samples: ``round(n / size)`` of exactly ``size``
    distinct samples each when ``n > size`` (one random permutation, cut short or continued
    from its start by less than ``size / 2``), else one of all ``n``.

    The number of acting agent-steps changes from batch to batch; a constant minibatch shape
    keeps the learner's memory flat (every new input shape makes oneDNN build new kernels and
    buffers, which the allocator then keeps) and never leaves a tiny
    remainder (a single sample's normalised advantage is NaN). Over epochs each sample is
    used about equally often: every epoch draws a new permutation.
    """
    perm = torch.randperm(n, device=device)
    if n <= size:
        return (perm,)
    k = round(n / size)
    if k * size > n:
        perm = torch.cat([perm, perm[: k * size - n]])
    return perm[: k * size].view(k, size).unbind(0)


def padded_length(n: int) -> int:
    """``n`` rounded up to the next power of two (``n >= 1``): a batch of varying size padded to
    this runs through the network in at most log2 distinct shapes."""
    return 1 << (n - 1).bit_length()


class Trainer:
    """Builds everything from a validated ``TrainConfig`` in ``run_dir``; ``run()`` trains.

    Construction and ``run()`` draw from ``self.streams``, the global generators seeded with
    ``cfg.seed`` (the network's initial weights, the collector's action samples, the minibatch
    permutations) and put back to the caller's state when they return; a resumed run restores
    the stream from its checkpoint. A run is reproducible from its config whatever else the
    process draws. The steps called on their own (``update``, ``validate``) draw from whatever
    the caller has installed.
    """

    BEST_WINDOW = 100
    """``best.pt`` is judged on the success rate of this many most recent episodes."""

    def __init__(self, cfg: TrainConfig, run_dir: Path, *, resume_from: Path | None = None, callbacks=()) -> None:
        self.cfg, self.run_dir = cfg, run_dir
        self.lock = RunLock(run_dir)  # one writer per run directory, released by close()
        self._owns_ray, self._closed = False, False
        self.streams = RandomStreams(cfg.seed, cuda=torch.device(cfg.device).type == "cuda")
        try:
            with self.streams:
                self._setup(cfg, resume_from, callbacks)
        except BaseException:
            self._release()
            raise

    def close(self) -> None:
        """Stop the collector and the validation environment, close the logger, release the run
        lock (and Ray, if the trainer started it). ``run()`` ends with it; a trainer built and not
        run is closed by this, or by leaving ``with Trainer(...) as trainer:``. Idempotent."""
        if self._closed:
            return
        self._closed = True
        try:
            self.collector.shutdown()
            if self._validation_env is not None:
                self._validation_env.close()
            self.logger.close()
        finally:
            self._release()

    def __enter__(self) -> Trainer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _release(self) -> None:
        """What the trainer holds beyond its objects: the run lock, and Ray if it started it."""
        if self._owns_ray:
            import ray

            ray.shutdown()
            self._owns_ray = False
        self.lock.release()

    @PER_HEAD_LOG_PROBS
    def _setup(self, cfg: TrainConfig, resume_from: Path | None, callbacks) -> None:
        """Everything but the lock: model, loss, optimizer, curriculum, collector, logger."""
        self.callbacks = list(callbacks)
        self.device = torch.device(cfg.device)
        self.env_overrides = env_overrides(cfg)
        probe = EnvFactory(cfg.env.scenario, self.env_overrides, 1, cfg.device, False)()
        self.shapes = ObservationShapes.from_spec(probe.observation_spec)
        if cfg.model.memory != "none" and self.shapes.history > 1:
            raise ConfigError(f"model.memory: {cfg.model.memory} needs observation.history: 1 (the recurrent core "
                              f"replaces the frame stack), got {self.shapes.history}")
        self.model = make_actor_critic(self.shapes, preset=cfg.model.preset, action_spec=probe.full_action_spec,
                                       memory=cfg.model.memory, critic=cfg.model.critic,
                                       goals=cfg.model.goals)
        if cfg.init_from != "none" and resume_from is None:
            self._init_weights(Path(cfg.init_from))
        self.model.to(self.device)
        self.compute_dtype = set_precision(self.model, cfg.model.precision, self.device)
        probe.close()
        self.policy = self.model.get_policy_operator()
        self.critic = self.model.get_value_operator()
        self.core = recurrent_core_of(self.model)
        if self.core is None:
            self.loss = make_loss(cfg.ppo.loss, self.policy, self.critic, ppo=cfg.ppo, value_head=loss_value_head(self.model))
        else:  # the trainer runs encoder and core over whole sequences; the loss runs the heads on them
            self.encode = encoder_operator_of(self.model)
            heads = self.model.get_policy_head(), self.model.get_value_head()
            self.loss = make_loss(cfg.ppo.loss, *heads, ppo=cfg.ppo)
        # values: computed with the actions in collection (the collector runs the whole
        # actor-critic), completed by ``rollout_values()``
        self.gae = GAE(gamma=cfg.ppo.gamma, lmbda=cfg.ppo.lmbda, value_network=None, average_gae=False)
        self.gae.set_keys(**AGENT_KEYS)
        self.optim = torch.optim.Adam(self.model.parameters(), lr=cfg.ppo.lr)
        decay, steps = cfg.ppo.lr_decay, cfg.ppo.lr_decay_steps
        self.sched = torch.optim.lr_scheduler.LambdaLR(self.optim, lambda s: decay ** (s / steps))
        self.counters = Counters()
        self.recent: deque[float] = deque(maxlen=self.BEST_WINDOW)  # success of the last episodes
        self.ckpt = CheckpointManager(self.run_dir / "checkpoints", cfg.checkpoint.keep_last)
        self.curriculum_state: dict[str, Any] | None = None
        self.stop_requested: str | None = None
        """The signal that asked the run to stop (it then checkpoints and returns)."""
        self.scheduler: CurriculumScheduler | None = None
        spec = load_scenario(cfg.env.scenario, **self.env_overrides)
        # H-frame observations: the environments emit single frames, stacked where read
        H, dt = self.shapes.history, spec.episode.control_period
        self.frames = FrameHistory(H, dt) if H > 1 else None
        self.collect_policy = stacked_policy(self.model, H, dt)
        collect_overrides = merge(self.env_overrides, {"observation": {"history": 1}})
        if cfg.curriculum != "none":
            self.scheduler = CurriculumScheduler(load_curriculum(cfg.curriculum, spec))
        if resume_from is not None:
            self.load_state(load(resume_from), source=resume_from)
        self.env_factory = EnvFactory(
            cfg.env.scenario, collect_overrides, cfg.env.num_envs, cfg.device, cfg.env.compile,
            stage=self.scheduler.stage_kwargs() if self.scheduler else None,
        )
        self.backend = collector_backend(cfg.collector)
        if self.backend == "ray":
            from mrta.collectors.ray import init_ray

            self._owns_ray = init_ray(cfg.ray)  # False where the caller (the CLI) already joined
        self.collector = make_collector(
            self.env_factory,
            self.collect_policy,
            backend=self.backend,
            ray=cfg.ray,
            num_workers=cfg.collector.num_workers,
            frames_per_batch=cfg.collector.frames_per_batch,
            device=cfg.device,
            seed=cfg.seed + self.counters.iterations,
            threads_per_worker=cfg.collector.threads_per_worker,
        )
        self._validation_env = None
        self.logger = MetricLogger(cfg, self.run_dir)
        if self.compute_dtype != torch.float32:
            self.logger.message(f"model.precision={cfg.model.precision}: encoder and trunk compute in {self.compute_dtype}")

    def _init_weights(self, path: Path) -> None:
        """The network from checkpoint ``path``'s weights (``init_from``), nothing else of its run."""
        state = load(path)
        try:
            weights = warm_start(self.model, state["model"], ObservationShapes(**state["observation_shapes"]))
        except (ValueError, KeyError, TypeError) as e:
            raise CheckpointError(f"init_from={path}: {first_line(e)}") from None
        restore(self.model, weights, path)

    # -- checkpoint state ----------------------------------------------------------------------
    def state(self) -> dict[str, Any]:
        return {
            "model": self.model.state_dict(),
            "optimizer": self.optim.state_dict(),
            "scheduler": self.sched.state_dict(),
            "loss": self.loss.state_dict(),
            "counters": dict(self.counters.__dict__),
            "rng": self.streams.state_dict(),
            "config": to_dict(self.cfg),
            "curriculum": self.curriculum_state,
            "observation_shapes": dict(self.shapes.__dict__),
        }

    def load_state(self, state: dict[str, Any], source: str | Path = "state") -> None:
        """Continue from ``state`` (``self.state()`` of a checkpoint ``source``); a
        ``CheckpointError`` of one line where it does not fit this configuration (another network,
        loss, optimizer or curriculum)."""
        restore(self.model, state["model"], source)
        try:
            self.optim.load_state_dict(state["optimizer"])
            self.sched.load_state_dict(state["scheduler"])
            self.loss.load_state_dict(state["loss"])
            self.counters = Counters(**state["counters"])
            self.streams.load_state_dict(state["rng"])
            self.curriculum_state = state.get("curriculum")
            if self.scheduler is not None and self.curriculum_state is not None:
                self.scheduler.load_state_dict(self.curriculum_state)
        except (KeyError, TypeError, ValueError, RuntimeError) as e:
            raise CheckpointError(f"resume from {source}: its run does not fit this configuration "
                                  f"(changed ppo.loss or curriculum?): {first_line(e)[:300]}") from None

    # -- the algorithm -------------------------------------------------------------------------
    def values(self, root: TensorDictBase) -> None:
        """``("agents", "state_value")`` for the robots in the episode; 0 for unused slots.

        ``root`` is ``[rows]``; the critic runs on every slot of ``padded_length(rows)`` rows
        (the last one repeated), so a varying number of rows reaches it in few shapes. With a
        recurrent core, from the state in ``root``'s ``recurrent_state``."""
        agents = root["agents"]
        rows = root.shape[0]
        take = torch.arange(padded_length(rows), device=agents.device).clamp_max(rows - 1)
        padded = TensorDict({"agents": agents[take]}, batch_size=take.shape)
        if self.core is None:
            value = self.critic(padded)["agents", "state_value"]
        else:  # one core step from the stored state (``recurrent_state`` of ``root``), no reset
            hidden = self.encode(padded)[HIDDEN]
            padded[MEMORY] = self.core.step(hidden, padded[STATE], torch.zeros_like(padded[IS_INIT].squeeze(-1)))[0]
            value = self.model.get_value_head()(padded)["agents", "state_value"]
        agents["state_value"] = value[:rows] * agents["slot_active"]

    def rollout_values(self, data: TensorDictBase) -> None:
        """``("agents", "state_value")`` of every step and of its next observation, for GAE.

        Each step's value came with its action (the collection policy is the whole
        actor-critic; unused slots are set to 0 here). A step's next observation is the
        following step's observation unless its arena reset in between, so the critic runs
        only on the batch's last step and on the steps that ended an episode (their next
        observation is the final one, which truncated episodes bootstrap from): a few percent
        of the batch instead of all of it twice.
        """
        agents = data["agents"]
        agents["state_value"] = agents["state_value"] * agents["slot_active"]
        nxt = data["next"]
        fresh = nxt["done"].squeeze(-1).clone()  # [arenas, T]
        fresh[:, -1] = True
        value = agents["state_value"].roll(-1, dims=1)
        ends = nxt[fresh]
        if self.frames is not None:
            arena, step = fresh.nonzero().unbind(-1)
            ends["agents", "observation"].update(self.frames.stack_next(arena, step, ends["agents", "observation"]))
        if self.core is not None:  # the next observation continues from the state after the step
            ends[STATE] = data[NEXT_STATE][fresh]
            ends[IS_INIT] = torch.zeros_like(data[IS_INIT][fresh])
        self.values(ends)
        value[fresh] = ends["agents", "state_value"]
        nxt["agents", "state_value"] = value

    def minibatch(self, batch: TensorDictBase, idx: torch.Tensor, where: torch.Tensor | None) -> TensorDictBase:
        """Agent-steps ``idx`` of ``batch``, with their ``H``-frame observation built from the frame
        history where the environments emit single frames (``where``: their batch positions)."""
        mb = batch[idx]
        if where is not None:
            mb["agents", "observation"].update(self.frames.stack(*where[idx].unbind(-1)))
        return mb

    def sequences(self, data: TensorDictBase) -> TensorDictBase:
        """``[sequences, T]``: every robot's steps of the batch, one sequence per robot in the
        episode (unused slots left out)."""
        agents = data["agents"]  # [arenas, T, R]
        seq = agents.permute(0, 2, 1).contiguous().reshape(-1, agents.shape[1])
        return seq[seq["slot_active"].squeeze(-1).any(-1)]

    def replay(self, seq: TensorDictBase) -> TensorDictBase:
        """The acting agent-steps of sequences ``seq`` (``[k, T]``), each with the core's output
        recomputed over its sequence from the stored state (gradients through time)."""
        td = TensorDict({"agents": seq}, batch_size=seq.shape)
        hidden = self.encode(td)[HIDDEN]
        td[MEMORY] = self.core.sequence(hidden, td[STATE], td[IS_INIT].squeeze(-1))
        flat = td["agents"][td["agents", "active"].squeeze(-1)]
        return TensorDict({"agents": flat}, batch_size=flat.batch_size)

    @PER_HEAD_LOG_PROBS
    def update(self, data: TensorDictBase) -> dict[str, float]:
        """GAE, then ``epochs`` passes of minibatches over the acting agent-steps."""
        p = self.cfg.ppo
        if self.frames is not None:
            self.frames.extend(data)
        with torch.no_grad():
            self.rollout_values(data)
            self.gae(data)
        agents = data["agents"]
        acting = agents["active"].squeeze(-1)
        if self.core is None:
            # [n] agent-steps where the robot was driving, without the collection's trunk output:
            # the loss's actor recomputes it (the critic reads that one), so minibatches need not
            # gather it
            flat = agents.exclude(HIDDEN[1:])[acting]
            batch = TensorDict({"agents": flat}, batch_size=flat.batch_size)
            where = acting.nonzero() if self.frames is not None else None  # [n, (arena, step, robot)]
            samples, size = batch.shape[0], p.minibatch_size
        else:  # minibatches of whole sequences: each robot's T steps of the batch
            batch = self.sequences(data)
            samples, size = batch.shape[0], max(1, p.minibatch_size // batch.shape[1])
        n = int(acting.sum())
        sums: dict[str, float] = {}
        count = 0
        for _ in range(p.epochs):
            for idx in minibatches(samples, size, device=batch.device):
                self.optim.zero_grad(set_to_none=True)
                parts = idx.split(p.microbatch_size) if p.microbatch_size else (idx,)
                for part in parts:  # the minibatch's mean loss, as a weighted sum over its parts
                    weight = len(part) / len(idx)
                    out = self.loss(self.minibatch(batch, part, where) if self.core is None else self.replay(batch[part]))
                    total = sum(v for k, v in out.items() if k.startswith("loss"))
                    if not torch.isfinite(total):
                        bad = [k for k, v in out.items() if k.startswith("loss") and not torch.isfinite(v).all()]
                        raise TrainingDiverged(
                            f"non-finite loss at iteration {self.counters.iterations} ({', '.join(bad)}); "
                            f"the last good checkpoint in {self.ckpt.dir} is untouched"
                        )
                    (total * weight).backward()
                    for k, v in out.items():
                        if isinstance(v, torch.Tensor) and v.numel() == 1:  # not the per-head entropy TensorDict
                            sums[k] = sums.get(k, 0.0) + float(v.detach()) * weight
                grad_norm = torch.nn.utils.clip_grad_norm_(self.model.parameters(), p.max_grad_norm)
                self.optim.step()
                self.sched.step()
                self.counters.updates += 1
                sums["grad_norm"] = sums.get("grad_norm", 0.0) + float(grad_norm)
                count += 1
        for name, param in self.model.named_parameters():
            if not torch.isfinite(param).all():
                raise TrainingDiverged(
                    f"parameter {name} became non-finite at iteration {self.counters.iterations}; "
                    f"the last good checkpoint in {self.ckpt.dir} is untouched"
                )
        self.counters.agent_steps += n
        metrics = {f"train/{k}": v / max(count, 1) for k, v in sums.items()}
        metrics["train/lr"] = self.optim.param_groups[0]["lr"]
        metrics["train/agent_steps_in_batch"] = n
        return metrics

    def advance_curriculum(self, data: TensorDictBase, outcomes: EpisodeOutcomes, metrics: dict[str, float]) -> EpisodeOutcomes:
        """Feed the batch to the scheduler, log per-stage metrics, push a promotion to every
        environment; returns the episodes of the current stage (what ``best.pt`` is judged on)."""
        sch = self.scheduler
        names = [s.name for s in sch.curriculum.stages]
        for sid in outcomes.stage_id.unique().tolist():
            mine = outcomes.select(outcomes.stage_id == sid)
            for m in ("success_rate", "goal_rate", "collision_rate", "timeout_rate", "mean_reward"):
                metrics[f"train/stage/{names[sid]}/{m}"] = float(mine.measure(m).mean())
        frames = int((data["stage_id"] == sch.stage).sum())
        promotion = sch.observe(outcomes, frames, run_frames=self.counters.frames)
        if promotion is None:
            current = outcomes.select(outcomes.stage_id == sch.stage)
        else:
            t0 = time.perf_counter()
            push_stage(self.collector, sch.stage_kwargs())
            metrics["curriculum/switch_seconds"] = time.perf_counter() - t0
            self.logger.message(
                f"curriculum: stage {promotion.old} ({names[promotion.old]}) -> {promotion.new} ({names[promotion.new]}) "
                f"after {promotion.frames} frames, {promotion.episodes} episodes"
                + (" (max_frames)" if promotion.forced else f", measure {promotion.measure:.3f}")
                + f"; pushed in {metrics['curriculum/switch_seconds'] * 1e3:.0f} ms"
            )
            self.recent.clear()  # best.pt is judged on the newest stage only (validation: the target task)
            if not self.cfg.eval.every_frames:
                self.counters.best_success = -1.0
            current = outcomes.select(outcomes.stage_id < 0)
        metrics["curriculum/stage"] = sch.stage
        if sch.smoothed is not None:
            metrics["curriculum/measure"] = sch.smoothed
        metrics["curriculum/episodes_in_stage"] = sch.episodes_in_stage
        self.curriculum_state = sch.state_dict()
        return current

    def validating(self) -> bool:
        """Whether validation runs now (``eval.final_stage_only``: not before the last stage)."""
        return not (self.cfg.eval.final_stage_only and self.scheduler is not None and not self.scheduler.final)

    @PER_HEAD_LOG_PROBS
    def validate(self) -> dict[str, float]:
        """Deterministic episodes of the current policy, in float32, on the validation seed, on the
        target task (``env.scenario`` with ``env.overrides``, new goals every episode; the policy
        alone, without ``env.deploy``), through the evaluation harness; ``eval/*`` metrics."""
        from mrta.eval.metrics import summarize
        from mrta.eval.runner import PROTOCOLS, run_episodes

        v = self.cfg.eval
        if self._validation_env is None:
            over = merge(self.env_overrides, PROTOCOLS["independent"])
            over = merge(over, {"sim": {"compile": self.cfg.env.compile}})
            self._validation_env = make_env(self.cfg.env.scenario, num_envs=v.num_envs, device=self.cfg.device, **over)
        # a float32 copy: the policy judged is the one scripts/eval.py and the exported actor run
        # (bfloat16 rounding moves near-tied bins), and a recurrent core's acting state stays the collector's
        model = copy.deepcopy(self.model).eval()
        set_precision(model, "float32", self.device)
        result = run_episodes(self._validation_env, model.get_policy_operator(), episodes=v.episodes, seed=v.seed)
        s = summarize(result.episodes, seed=v.seed)
        keys = ("success_rate", "collision_rate", "timeout_rate", "goal_rate", "makespan_mean", "linear_velocity_mean",
                "reverse_fraction", "duplicate_goal_events")
        out = {f"eval/{k}": float(s[k]) for k in keys if s[k] is not None}
        out["eval/seconds"] = result.wall_seconds
        self.logger.message(
            f"validation at {self.counters.frames} frames: success {s['success_rate']:.3f} "
            f"[{s['success_rate_ci95'][0]:.3f}, {s['success_rate_ci95'][1]:.3f}], collisions {s['collision_rate']:.3f} "
            f"({v.episodes} episodes, seed {v.seed}, {result.wall_seconds:.0f} s)"
        )
        return out

    def _stop_on_signals(self) -> dict[str, Any]:
        """SIGTERM / SIGINT end the run after the current iteration, with a checkpoint (a second
        signal stops at once). Returns what ``_restore_signals`` needs."""
        saved: dict[str, Any] = {}
        if threading.current_thread() is not threading.main_thread():
            return saved

        def handler(signum, frame):
            if self.stop_requested:
                raise KeyboardInterrupt
            self.stop_requested = signal.Signals(signum).name
            self.logger.message(f"{self.stop_requested}: stopping after this iteration (again to stop now)")

        for sig in (signal.SIGTERM, signal.SIGINT):
            saved[sig] = signal.signal(sig, handler)
        return saved

    def push_weights(self) -> None:
        """The new policy weights to every collector; Ray actors get CPU copies (they step on CPU
        whatever device the learner is on)."""
        if self.backend == "ray":
            self.collector.update_policy_weights_(TensorDict.from_module(self.collect_policy).data.to("cpu"))
        else:
            self.collector.update_policy_weights_()

    def run(self) -> Counters:
        """Train to ``collector.total_frames`` (or a stop signal), drawing from ``self.streams``."""
        with self.streams:
            return self._run()

    @PER_HEAD_LOG_PROBS
    def _run(self) -> Counters:
        cfg = self.cfg
        every = cfg.checkpoint.every_frames
        next_ckpt = (self.counters.frames // every + 1) * every
        self.logger.start(self.counters.frames, cfg.collector.total_frames)
        self.stop_requested = None
        saved_handlers = self._stop_on_signals()
        t_last = t_wait = time.perf_counter()
        steal_meter = StealMeter()
        try:
            for data in batches(self.collector, self.backend):
                data = data.reshape(-1, data.shape[-1]) if data.ndim > 2 else data
                data = data.to(self.device)  # Ray actors collect on CPU for a learner anywhere
                t_data = time.perf_counter()
                frames = data.numel()
                outcomes = EpisodeOutcomes.from_batch(data)
                stats = episode_stats(data, outcomes)
                metrics = self.update(data)
                self.push_weights()
                self.counters.frames += frames
                self.counters.iterations += 1
                now = time.perf_counter()
                metrics.update({f"train/{k}": v for k, v in stats.items()})
                metrics["train/fps"] = frames / (now - t_last)
                metrics["train/agent_fps"] = metrics["train/agent_steps_in_batch"] / (now - t_last)
                metrics["train/frames"] = self.counters.frames
                metrics["time/collection_s"] = t_data - t_wait  # waiting for the batch
                metrics["time/update_s"] = now - t_data  # GAE, PPO epochs, weights pushed
                steal = steal_meter.fraction()
                if steal is not None:  # the hypervisor's share of this batch's CPU time (mrta.host)
                    metrics["time/cpu_steal"] = steal
                t_last = now
                if self.scheduler is not None:
                    outcomes = self.advance_curriculum(data, outcomes, metrics)
                self.recent.extend(outcomes.success.float().tolist())
                window_full = len(self.recent) == self.recent.maxlen
                success = sum(self.recent) / len(self.recent) if window_full else None
                if success is not None:
                    metrics["train/success_rate_window"] = success
                for cb in self.callbacks:
                    cb(self, data, metrics)
                self.logger.log(metrics, self.counters.frames)
                done = self.counters.frames >= cfg.collector.total_frames or self.stop_requested is not None
                if cfg.eval.every_frames:  # best.pt on validation episodes
                    success = None
                    if (self.counters.frames >= self.counters.next_validation or done) and self.validating():
                        v = cfg.eval.every_frames
                        self.counters.next_validation = (self.counters.frames // v + 1) * v
                        val = self.validate()
                        self.logger.log(val, self.counters.frames)
                        success = val["eval/success_rate"]
                best = success is not None and success > self.counters.best_success
                if best:
                    self.counters.best_success = success
                periodic = self.counters.frames >= next_ckpt or done
                if periodic:
                    next_ckpt = (self.counters.frames // every + 1) * every
                if periodic or best:
                    self.ckpt.save(self.state(), self.counters.frames, periodic=periodic, best=best)
                if done:
                    break
                t_wait = time.perf_counter()
        except WorkerDied:  # the learner's state is whole: keep it, so resume=auto loses nothing
            self.ckpt.save(self.state(), self.counters.frames, periodic=True, best=False)
            raise
        finally:
            for sig, old in saved_handlers.items():
                signal.signal(sig, old)
            self.close()
        return self.counters


def prepare_run_dir(cfg: TrainConfig) -> tuple[Path, Path | None]:
    """The run directory and the checkpoint to resume from; never overwrites an existing run."""
    run_dir = Path(cfg.runs_dir) / cfg.exp_name
    if cfg.init_from != "none":
        load(cfg.init_from)  # CheckpointError before anything is created
    if cfg.resume == "none":
        if run_dir.exists():
            raise FileExistsError(
                f"run directory {run_dir} already exists: choose another exp_name, or resume=auto to continue it"
            )
        run_dir.mkdir(parents=True)
        (run_dir / "config.yaml").write_text(config_to_yaml(cfg))
        return run_dir, None
    if cfg.resume == "auto":
        latest = CheckpointManager(run_dir / "checkpoints", cfg.checkpoint.keep_last).latest()
        if latest is None:
            raise FileNotFoundError(f"resume=auto: no checkpoint under {run_dir / 'checkpoints'}")
        return run_dir, latest
    path = Path(cfg.resume)
    load(path)  # CheckpointError for a missing file, a directory or a file that is not a checkpoint
    run_dir.mkdir(parents=True, exist_ok=True)
    return run_dir, path

