"""The exported policy as a ROS 2 node on one robot of the team (needs a ROS 2 install with
rclpy, sensor_msgs, nav_msgs and geometry_msgs; pip cannot install them).

    python examples/ros2_node.py --policy pretrained/mrta_full_task_actor.onnx \
        --robot 0 --team tb3_0 tb3_1 tb3_2 tb3_3

Subscribes to this robot's ``/<ns>/scan``, every team-mate's ``/<ns>/odom`` (poses in one shared
frame) and ``/goals`` (``geometry_msgs/PoseArray``), and, for a policy trained with
``observation.movers`` or with the mover shield on the simulator's tracks, the moving obstacles' tracks on
``/<ns>/tracked_obstacles`` (``--tracks``;
``obstacle_detector/Obstacles`` from the obstacle_detector package's tracker, with its
``frame_id`` the poses' frame); every control period (0.1 s) it publishes ``/<ns>/cmd_vel``,
through the safety layers of the policy's scenario (for the shipped actor the four of its
``env.deploy``, the mover shield on the robot's own scan tracks: no tracks topic needed);
``--stop-distance``, ``--mover-shield`` and the like replace single values.
All logic lives in ``mrta.deploy`` (``PolicyRunner`` and the message readers ``scan_of``,
``pose_of``, ``goals_of``, ``tracks_of``), which the
tests cover; this file only moves messages. The first command after ``/goals`` arrives starts
the episode (``PolicyRunner.reset``); a new ``/goals`` message starts a new one.
"""

from __future__ import annotations

import argparse
import math

import numpy as np
import rclpy
from geometry_msgs.msg import PoseArray, Twist
from nav_msgs.msg import Odometry
from rclpy.node import Node
from sensor_msgs.msg import LaserScan as LaserScanMsg

from mrta.deploy import LaserScan, PolicyRunner
from mrta.deploy.bags import goals_of, pose_of, scan_of, topic, tracks_of


class PolicyNode(Node):
    def __init__(self, policy: str, robot: int, team: list[str], tracks: str, stop_distance: float | None,
                 mover_shield: float | None, stall_recovery: float | None, held_goal_margin: float | None) -> None:
        super().__init__(f"mrta_policy_{team[robot] or 'robot'}")
        self.runner = PolicyRunner(policy, robot=robot, stop_distance=stop_distance, mover_shield=mover_shield,
                                   stall_recovery=stall_recovery, held_goal_margin=held_goal_margin)
        self.robot, self.team = robot, team
        self.scan: LaserScan | None = None
        self.poses = np.full((len(team), 3), np.nan)
        self.goals: np.ndarray | None = None
        self.movers: np.ndarray | None = None if self.runner.reads_tracks else np.zeros((0, 5))
        self.started = False
        if self.runner.reads_tracks:  # the message package is needed only when the policy or the shield reads tracks
            from obstacle_detector.msg import Obstacles

            self.create_subscription(Obstacles, topic(team[robot], tracks), self.on_tracks, 10)
        self.create_subscription(LaserScanMsg, topic(team[robot], "scan"), self.on_scan, 10)
        for i, ns in enumerate(team):
            self.create_subscription(Odometry, topic(ns, "odom"), lambda m, i=i: self.on_odom(i, m), 10)
        self.create_subscription(PoseArray, "/goals", self.on_goals, 10)
        self.cmd = self.create_publisher(Twist, topic(team[robot], "cmd_vel"), 10)
        self.create_timer(self.runner.dt, self.on_tick)

    def on_scan(self, m: LaserScanMsg) -> None:
        self.scan = scan_of(m)

    def on_odom(self, i: int, m: Odometry) -> None:
        self.poses[i] = pose_of(m)

    def on_tracks(self, m) -> None:
        self.movers = tracks_of(m)

    def on_goals(self, m: PoseArray) -> None:
        self.goals = goals_of(m)
        self.started = False

    def on_tick(self) -> None:
        if self.scan is None or self.goals is None or self.movers is None or np.isnan(self.poses).any():
            return
        step = self.runner.act if self.started else self.runner.reset
        v, w = step(self.scan, self.poses, self.goals, movers=self.movers)
        self.started = True
        msg = Twist()
        msg.linear.x, msg.angular.z = v, w
        self.cmd.publish(msg)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--policy", required=True, help="exported ONNX actor (scripts/export.py format=onnx)")
    p.add_argument("--robot", type=int, default=0, help="this robot's slot in --team")
    p.add_argument("--team", nargs="+", default=[""], help="robot namespaces in slot order")
    p.add_argument("--tracks", default="tracked_obstacles",
                   help="moving-obstacle tracks (obstacle_detector/Obstacles) under this robot's namespace, or an "
                        "absolute topic; read only by a policy trained with observation.movers or the mover shield")
    p.add_argument("--stop-distance", type=float, default=None,
                   help="collision monitor margin (m): the linear command capped short of the scan's returns")
    p.add_argument("--mover-shield", type=float, default=None,
                   help="mover shield horizon (s): commands that would come near a tracked mover replaced")
    p.add_argument("--stall-recovery", type=float, default=None,
                   help="stall recovery turn (s): a robot that stayed within 2 cm for 2 s turns in place this long")
    p.add_argument("--held-goal-margin", type=float, default=None,
                   help="held-goal keep-out (m): the linear command capped so the robot stays this far outside goals others hold")
    a = p.parse_args()
    for name in ("stop_distance", "mover_shield", "stall_recovery", "held_goal_margin"):
        if getattr(a, name) is not None and not (math.isfinite(getattr(a, name)) and getattr(a, name) > 0):
            p.error(f"--{name.replace('_', '-')} must be > 0 and finite, got {getattr(a, name)}")
    rclpy.init()
    node = PolicyNode(a.policy, a.robot, a.team, a.tracks, a.stop_distance, a.mover_shield, a.stall_recovery,
                      a.held_goal_margin)
    try:
        rclpy.spin(node)
    finally:
        node.destroy_node()
        rclpy.shutdown()


if __name__ == "__main__":
    main()
