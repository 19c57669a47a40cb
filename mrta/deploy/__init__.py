"""Running the exported policy outside the simulator: ``PolicyRunner`` (numpy + onnxruntime,
no torch) turns ROS-convention inputs into a twist; ``mrta.deploy.bags`` replays ROS bags."""

from mrta.deploy.runner import LaserScan, PolicyRunner, ScanResampler

__all__ = ["LaserScan", "PolicyRunner", "ScanResampler"]
