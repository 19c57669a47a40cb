# Everything a new machine needs lives here: `make test` builds .venv from nothing.
PYTHON ?= python3.11
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: install test test-all lint bench train reproduce curriculum finetune assignment demo clean

$(PY):
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --upgrade pip

# torch first, so nothing that depends on it pulls another build. pip takes the CPU build where one
# is on its find-links path (this project's machines); elsewhere add
# `--index-url https://download.pytorch.org/whl/cpu` to that line for the CPU wheel.
$(STAMP): $(PY) pyproject.toml
	$(PY) -m pip install torch==2.13.0
	$(PY) -m pip install -e '.[dev]'
	touch $(STAMP)

install: $(STAMP)

test: $(STAMP)
	$(PY) -m pytest

test-all: $(STAMP)
	$(PY) -m pytest -m ''

lint: $(STAMP)
	$(VENV)/bin/ruff check mrta tests benchmarks scripts examples

# The shipped policy on 100 full-task episodes: demo/report.md, report.json, a trajectory PNG and
# an episode GIF (scripts/demo.py; a second run replaces the previous demo output).
demo: $(STAMP)
	$(PY) scripts/demo.py

bench: $(STAMP)
	$(PY) benchmarks/bench_env.py

train: $(STAMP)
	$(PY) scripts/train.py $(ARGS)

# The shipped policy's recipe from scratch in one command (pretrained/README.md): `curriculum`, then
# `finetune` from its best.pt, then `assignment` from that, whose last.pt is the policy; 25.0 M
# frames in all, 1 h 01 min uninterrupted on two cores (the model card's machine).
reproduce: $(STAMP)
	$(MAKE) curriculum
	$(MAKE) finetune
	$(MAKE) assignment

# Step 1: the curriculum for 21.0 M frames (50-75 minutes), validation every 6 M frames and at
# the end on the validation seed choosing best.pt.
curriculum: $(STAMP)
	$(PY) scripts/train.py preset=default exp_name=curriculum curriculum=default \
		collector.total_frames=21000000 logger.progress_bar=false checkpoint.every_frames=2000000 \
		checkpoint.keep_last=40 eval.every_frames=6000000

# Step 2: step 1's best.pt fine-tuned on the full task with new goals every episode at a low
# constant lr for 2.02 M frames (123 batches, 6-11 minutes), validated every 1 M frames.
finetune: $(STAMP)
	$(PY) scripts/train.py preset=default exp_name=finetune init_from=runs/curriculum/checkpoints/best.pt \
		env.overrides.goals.resample=every_episode ppo.lr=0.00015 ppo.lr_decay=1.0 \
		collector.total_frames=2015232 logger.progress_bar=false checkpoint.every_frames=1000000 \
		checkpoint.keep_last=40 eval.every_frames=1000000

# Step 3: step 2's best.pt fine-tuned the same way with the team's matching in the observation
# (observation.assignment; its new weights start at zero) and progress towards the matched goal
# paid at 30 per metre (assigned_progress weight 3), 6-16 minutes; the policy is this run's
# last.pt (its best.pt, chosen on success alone, can be its first batch, before the matching is
# learned: model card).
assignment: $(STAMP)
	$(PY) scripts/train.py preset=default exp_name=assignment init_from=runs/finetune/checkpoints/best.pt \
		env.overrides.goals.resample=every_episode env.overrides.observation.assignment=true \
		'env.overrides.reward.terms={assigned_progress: {weight: 3.0}, obstacle: {weight: 0.2, clip_max: 0.0}, time: {weight: 0.1}}' \
		ppo.lr=0.00015 ppo.lr_decay=1.0 collector.total_frames=2015232 logger.progress_bar=false \
		checkpoint.every_frames=1000000 checkpoint.keep_last=40 eval.every_frames=1000000

clean:
	rm -rf $(VENV) .pytest_cache
