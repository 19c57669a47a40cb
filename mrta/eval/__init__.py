"""Evaluation: the harness (``runner``), metrics (``metrics``), baselines (``baselines``), reports and pictures."""
