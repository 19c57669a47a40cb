"""Curriculum: schema validation, promotion rules, live stage switches in collector workers, resume."""

import pytest
import torch
import yaml

from mrta.config import ConfigError
from mrta.curriculum import CurriculumScheduler, EpisodeOutcomes, load_curriculum
from mrta.envs import load_scenario
from mrta.train.checkpoint import load
from mrta.train.cli import main

ONE = {"robots": {"count": 1}, "goals": {"count": 1}, "static_obstacles": {"circles": 0, "boxes": 0},
       "moving_obstacles": {"count": 0}}
TWO = {**ONE, "robots": {"count": 2}, "goals": {"count": 2}}


def curriculum(*criteria, last=None, **stage0):
    stages = [{"name": f"s{i}", "scenario": ONE, "completion_criteria": c, **(stage0 if i == 0 else {})}
              for i, c in enumerate(criteria)]
    stages.append({"name": "last", "scenario": TWO, **(last or {})})
    return {"name": "test", "stages": stages}


def outcomes(success, stage=0, collision=None):
    success = torch.tensor(success, dtype=torch.bool)
    n = success.numel()
    return EpisodeOutcomes(
        stage_id=torch.full((n,), stage), success=success,
        collision=torch.zeros(n, dtype=torch.bool) if collision is None else torch.tensor(collision),
        timeout=~success, goal_rate=success.float(),
        robot_return=torch.stack((success.float() * 100, torch.zeros(n)), -1),  # robot 1 not in the episode
        in_episode=torch.tensor([[True, False]]).expand(n, 2), cause=torch.zeros(n, 2, dtype=torch.long),
    )


# -- scheduler ---------------------------------------------------------------------------------
def test_promotion_exactly_at_threshold_once_the_window_is_full():
    sch = CurriculumScheduler(load_curriculum(curriculum({"measure": "success_rate", "threshold": 0.75, "window": 4})))
    assert sch.observe(outcomes([1, 1, 1]), frames=10) is None  # window not full yet
    p = sch.observe(outcomes([0]), frames=10)  # 3/4 = 0.75: exactly at the threshold
    assert p is not None and (p.old, p.new, p.episodes, p.frames, p.forced) == (0, 1, 4, 20, False)
    assert p.measure == pytest.approx(0.75)
    assert sch.stage == 1 and sch.episodes_in_stage == 0 and len(sch.window) == 0


def test_just_below_threshold_does_not_promote():
    sch = CurriculumScheduler(load_curriculum(curriculum({"measure": "success_rate", "threshold": 0.76, "window": 4})))
    assert sch.observe(outcomes([1, 1, 1, 0]), frames=10) is None
    assert sch.stage == 0


def test_min_episodes_and_min_frames_hold_promotion_back():
    crit = {"measure": "success_rate", "threshold": 0.5, "window": 2, "min_episodes": 5, "min_frames": 100}
    sch = CurriculumScheduler(load_curriculum(curriculum(crit)))
    assert sch.observe(outcomes([1, 1]), frames=60) is None  # 2 episodes < 5
    assert sch.observe(outcomes([1, 1, 1]), frames=30) is None  # 90 frames < 100
    assert sch.observe(outcomes([]), frames=10) is not None  # 5 episodes, 100 frames


def test_smoothing_delays_promotion():
    crit = {"measure": "success_rate", "threshold": 0.9, "window": 2, "smoothing": 0.5}
    sch = CurriculumScheduler(load_curriculum(curriculum(crit)))
    assert sch.observe(outcomes([0, 0]), frames=1) is None
    assert sch.smoothed == 0.0
    assert sch.observe(outcomes([1, 1]), frames=1) is None  # 0.5 * 0 + 0.5 * 1
    assert sch.smoothed == pytest.approx(0.5)
    assert sch.observe(outcomes([1, 1]), frames=1) is None  # 0.75
    assert sch.observe(outcomes([1, 1]), frames=1) is None  # 0.875
    assert sch.observe(outcomes([1, 1]), frames=1) is not None  # 0.9375


def test_lower_is_better_measures_promote_below_threshold():
    crit = {"measure": "collision_rate", "threshold": 0.25, "window": 4}
    sch = CurriculumScheduler(load_curriculum(curriculum(crit)))
    assert sch.observe(outcomes([1, 1, 1, 1], collision=[True, True, False, False]), frames=1) is None
    assert sch.observe(outcomes([1, 1], collision=[False, False]), frames=1) is not None  # 1/4


def test_only_the_current_stages_episodes_count():
    sch = CurriculumScheduler(load_curriculum(curriculum({"measure": "success_rate", "threshold": 0.5, "window": 2},
                                                         {"measure": "success_rate", "threshold": 0.5, "window": 2})))
    sch.observe(outcomes([1, 1]), frames=1)
    assert sch.stage == 1
    assert sch.observe(outcomes([1, 1, 1], stage=0), frames=0) is None  # episodes begun before the switch
    assert sch.episodes_in_stage == 0


def test_max_frames_forces_promotion_and_the_last_stage_is_final():
    cur = {"name": "t", "stages": [{"name": "a", "scenario": ONE, "max_frames": 50}, {"name": "b", "scenario": TWO}]}
    sch = CurriculumScheduler(load_curriculum(cur))
    assert sch.observe(outcomes([0]), frames=49) is None
    p = sch.observe(outcomes([0]), frames=1)
    assert p.forced and p.measure is None and sch.final
    assert sch.observe(outcomes([1] * 500, stage=1), frames=10**9) is None and sch.stage == 1


def test_stage_kwargs_carry_the_replay_stages():
    cur = curriculum({"measure": "success_rate", "threshold": 0.0, "window": 1}, last={"replay": 0.2})
    sch = CurriculumScheduler(load_curriculum(cur))
    assert sch.stage_kwargs() == {"stage": ONE, "stage_id": 0, "replay": {}, "replay_fraction": 0.0}
    sch.observe(outcomes([1]), frames=1)
    assert sch.stage_kwargs() == {"stage": TWO, "stage_id": 1, "replay": {0: ONE}, "replay_fraction": 0.2}


def test_state_round_trip_and_a_mismatched_curriculum_is_refused():
    crit = {"measure": "success_rate", "threshold": 0.9, "window": 3, "smoothing": 0.5}
    sch = CurriculumScheduler(load_curriculum(curriculum({"measure": "success_rate", "threshold": 0.0, "window": 1}, crit)))
    sch.observe(outcomes([1]), frames=7)
    sch.observe(outcomes([1, 0], stage=1), frames=5)
    other = CurriculumScheduler(load_curriculum(curriculum({"measure": "success_rate", "threshold": 0.0, "window": 1}, crit)))
    other.load_state_dict(sch.state_dict())
    assert other.state_dict() == sch.state_dict() and other.stage == 1 and list(other.window) == [1.0, 0.0]
    renamed = curriculum({"measure": "success_rate", "threshold": 0.0, "window": 1}, crit)
    renamed["stages"][1]["name"] = "renamed"
    with pytest.raises(ValueError, match="does not have"):
        CurriculumScheduler(load_curriculum(renamed)).load_state_dict(sch.state_dict())


# -- validation --------------------------------------------------------------------------------
GOOD = {"measure": "success_rate", "threshold": 0.5}


@pytest.mark.parametrize(
    "data, match",
    [
        ({"stages": []}, "non-empty list"),
        ({"stages": [{"name": "a", "scenario": ONE, "completion_criteria": GOOD, "bogus": 1}, {"name": "b"}]},
         r"stage 0 \(a\): unknown key 'bogus'"),
        ({"stages": [{"name": "a", "completion_criteria": {"threshold": 0.5}}, {"name": "b"}]},
         r"stage 0 \(a\): missing key 'completion_criteria.measure'"),
        ({"stages": [{"name": "a", "completion_criteria": {**GOOD, "threshold": 1.5}}, {"name": "b"}]},
         r"stage 0 \(a\): completion_criteria.threshold must be in \[0, 1\]"),
        ({"stages": [{"name": "a", "completion_criteria": {**GOOD, "measure": "fun"}}, {"name": "b"}]},
         r"stage 0 \(a\): completion_criteria.measure must be one of"),
        ({"stages": [{"name": "a", "completion_criteria": {**GOOD, "smoothing": 1.0}}, {"name": "b"}]},
         r"completion_criteria.smoothing must be in \[0, 1\)"),
        ({"stages": [{"name": "a"}, {"name": "b"}]}, r"stage 0 \(a\): completion_criteria is missing"),
        ({"stages": [{"name": "a", "completion_criteria": GOOD}, {"name": "b", "completion_criteria": GOOD}]},
         r"stage 1 \(b\): completion_criteria must be absent on the last stage"),
        ({"stages": [{"name": "a", "replay": 0.1}]}, r"stage 0 \(a\): replay must be 0 on the first stage"),
        ({"stages": [{"name": "a", "completion_criteria": GOOD}, {"name": "a"}]}, r"stage 1 \(a\): name"),
        ({"stages": [{"name": "a", "completion_criteria": GOOD}, {"name": "b", "scenario": {"robots": {"count": 5}}}]},
         r"stage 1 \(b\): scenario: robots.count"),
        ({"stages": [{"name": "a", "completion_criteria": GOOD}, {"name": "b", "scenario": {"moving_obstacles": {"count": 3}}}]},
         r"stage 1 \(b\): scenario: .*moving_obstacles.count=3 exceeds the environment's 2 slots"),
        ({"stages": [{"name": "a", "completion_criteria": GOOD},
                     {"name": "b", "scenario": {"static_obstacles": {"circle_radius": [0.5, 0.5], "box_half_size": [0.5, 0.5]}}}]},
         r"stage 1 \(b\): scenario: (arena.size .* too small|could not place)"),
        ({"stages": [{"name": "a"}], "extra": 1}, "curriculum: unknown key 'extra'"),
    ],
)
def test_bad_curricula_are_rejected_naming_stage_and_key(data, match):
    with pytest.raises(ConfigError, match=match):
        load_curriculum(data, load_scenario("full"))


def test_every_shipped_curriculum_is_valid_for_the_default_environment():
    from mrta.curriculum.stages import CURRICULUM_DIR
    from mrta.train.config import load_train_config

    for path in CURRICULUM_DIR.glob("*.yaml"):
        cfg = load_train_config({"curriculum": str(path)})
        assert len(load_curriculum(cfg.curriculum)) >= 2


def test_unknown_curriculum_name_exits_before_creating_the_run(tmp_path, capsys):
    assert main(["preset=smoke", f"runs_dir={tmp_path}", "curriculum=nope"]) == 2
    assert "curriculum 'nope'" in capsys.readouterr().err
    assert not any(tmp_path.iterdir())


# -- live switch in worker processes -----------------------------------------------------------
def test_stage_switch_reaches_two_worker_processes_without_rebuilding():
    from mrta.collectors import EnvFactory, make_collector, push_stage
    from mrta.models import ObservationShapes, make_actor_critic

    overrides = {"episode": {"t_max": 1.0}}  # 10-step episodes: every arena resets within a batch
    factory = EnvFactory("single", overrides, num_envs=4, stage={"stage": ONE, "stage_id": 0})
    probe = factory()
    model = make_actor_critic(ObservationShapes.from_spec(probe.observation_spec), action_spec=probe.full_action_spec)
    collector = make_collector(factory, model.get_policy_operator(), num_workers=2, frames_per_batch=2 * 4 * 16)
    try:
        it = iter(collector)
        first = next(it)
        assert (first["stage_id"] == 0).all()
        push_stage(collector, {"stage": {**TWO, "episode": {"t_max": 1.0}}, "stage_id": 1})
        batches = [next(it) for _ in range(2)]
        ids = batches[0]["stage_id"]
        assert (ids == 1).any()
        assert (batches[1]["stage_id"] == 1).all()  # every arena has reset into the new stage
        robots = batches[1]["agents", "slot_active"].squeeze(-1).sum(-1)
        assert (robots == 2).all()
    finally:
        collector.shutdown()


# -- training integration ----------------------------------------------------------------------
def test_training_with_a_curriculum_promotes_logs_and_resumes(tmp_path):
    path = tmp_path / "quick.yaml"
    path.write_text(yaml.safe_dump(curriculum({"measure": "success_rate", "threshold": 0.0, "window": 1},
                                              {"measure": "success_rate", "threshold": 1.0, "window": 10**6},
                                              last={"replay": 0.5})))
    args = ["preset=smoke", f"runs_dir={tmp_path}", "exp_name=cur", f"curriculum={path}"]
    assert main(args) == 0
    run = tmp_path / "cur"
    state = load(run / "checkpoints" / "last.pt")["curriculum"]
    assert state["stage"] == 1 and state["stage_name"] == "s1"
    assert [h["old_name"] for h in state["history"]] == ["s0"]
    assert "curriculum: stage 0 (s0) -> 1 (s1)" in (run / "events.log").read_text()
    logged = {str(p.relative_to(run / "logs" / "scalars").with_suffix("")) for p in run.rglob("*.csv")}
    assert {"curriculum/stage", "curriculum/switch_seconds", "train/stage/s0/success_rate"} <= logged
    assert main([*args, "resume=auto", "collector.total_frames=768"]) == 0
    resumed = load(run / "checkpoints" / "last.pt")
    assert resumed["counters"]["frames"] == 768
    assert resumed["curriculum"]["stage"] == 1 and resumed["curriculum"]["history"] == state["history"]
    assert resumed["curriculum"]["episodes_in_stage"] > state["episodes_in_stage"]


@pytest.mark.parametrize("final_only, validations", [("true", 0), ("false", 2)])
def test_validation_waits_for_the_last_stage(tmp_path, final_only, validations):
    path = tmp_path / "stuck.yaml"  # the first stage is never completed
    path.write_text(yaml.safe_dump(curriculum({"measure": "success_rate", "threshold": 1.0, "window": 10**6})))
    args = ["preset=smoke", f"runs_dir={tmp_path}", "exp_name=cur", f"curriculum={path}", "eval.every_frames=256",
            "eval.episodes=2", "eval.num_envs=2", f"eval.final_stage_only={final_only}"]
    assert main(args) == 0
    events = tmp_path / "cur" / "events.log"  # written at the first event
    assert (events.read_text() if events.exists() else "").count("validation at") == validations
    assert (tmp_path / "cur" / "checkpoints" / "best.pt").is_file() == bool(validations)


def test_every_key_of_the_shipped_curricula_is_commented():
    from mrta.curriculum.stages import CURRICULUM_DIR

    for path in CURRICULUM_DIR.glob("*.yaml"):
        for n, line in enumerate(path.read_text().splitlines(), 1):
            if line.strip() and not line.strip().startswith("#") and not line.rstrip().endswith(":"):
                assert "#" in line, f"{path.name}:{n}"


def test_slot_overrides_give_the_environment_the_obstacle_slots_its_stages_need():
    from mrta.curriculum import slot_overrides

    assert slot_overrides(load_curriculum("default"), load_scenario("full")) == {}
    # single has no obstacle slots; the default stages use up to 6 + 6 static obstacles (its
    # last stage adds no moving obstacle to single, which has none)
    single = load_scenario("single")
    assert slot_overrides(load_curriculum("default"), single) == {"static_obstacles": {"circle_slots": 6, "box_slots": 6}}
    movers = {"stages": [{"name": "a", "scenario": {"moving_obstacles": {"count": 1}},
                          "completion_criteria": {"measure": "success_rate", "threshold": 0.5}}, {"name": "b"}]}
    need = slot_overrides(load_curriculum(movers), single)
    assert need == {"moving_obstacles": {"slots": 1}}
    load_curriculum(movers, load_scenario("single", **need))  # now spawns


def test_smoke_preset_runs_the_default_curriculum(tmp_path):
    """The smoke preset's scenario has no obstacle slots; the curriculum's stages size them."""
    assert main(["preset=smoke", f"runs_dir={tmp_path}", "exp_name=cur", "curriculum=default"]) == 0
    assert load(tmp_path / "cur" / "checkpoints" / "last.pt")["curriculum"]["stage"] == 0


def test_the_logged_episode_reward_is_the_curriculums_mean_reward_measure():
    """One definition: a 1-robot episode (return 10) and a 4-robot one (returns 0) read 5.0 in both
    (the mean over episodes of each episode's robot mean), not 2.0 (the mean over robot-episodes)."""
    from tensordict import TensorDict

    from mrta.train.trainer import episode_stats

    used = torch.tensor([[True, False, False, False], [True, True, True, True]])
    out = EpisodeOutcomes(
        stage_id=torch.zeros(2), success=torch.ones(2, dtype=torch.bool), collision=torch.zeros(2, dtype=torch.bool),
        timeout=torch.zeros(2, dtype=torch.bool), goal_rate=torch.ones(2),
        robot_return=torch.tensor([[10.0, 0, 0, 0], [0, 0, 0, 0]]), in_episode=used, cause=torch.zeros(2, 4, dtype=torch.long))
    data = TensorDict({"agents": {"active": torch.ones(1, 1, 4, 1, dtype=torch.bool)},
                       "next": {"agents": {"reward_terms": {"goal": torch.ones(1, 1, 4, 1)}}}}, batch_size=[1, 1])
    stats = episode_stats(data, out)
    assert float(out.measure("mean_reward").mean()) == stats["episode_reward"] == 5.0
    assert stats["episode_reward/robot_0"] == 5.0 and stats["episode_reward/robot_1"] == 0.0
    assert stats["reward_terms/goal"] == 1.0
