# Everything a new machine needs lives here: `make test` builds .venv from nothing.
PYTHON ?= python3.11
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed

.PHONY: install test test-all lint bench train reproduce curriculum finetune demo clean

$(PY):
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --upgrade pip

# torch first: pip then takes the CPU wheel on disk instead of downloading a CUDA build.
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

# The shipped policy from scratch in one command (pretrained/README.md): `curriculum`, then
# `finetune` from its best.pt; about two and a half hours on two cores.
reproduce: $(STAMP)
	$(MAKE) curriculum
	$(MAKE) finetune

# Step 1: the curriculum for two hours of wall clock (SIGTERM then writes last.pt), validation every
# 6 M frames on the validation seed choosing best.pt.
curriculum: $(STAMP)
	timeout -s TERM 7200 $(PY) scripts/train.py preset=default exp_name=curriculum curriculum=default \
		collector.total_frames=300000000 logger.progress_bar=false checkpoint.every_frames=2000000 \
		checkpoint.keep_last=40 eval.every_frames=6000000; test $$? -eq 0 -o $$? -eq 124

# Step 2: step 1's best.pt fine-tuned on the full task with new goals every episode at a low
# constant lr for 3.01 M frames (184 batches, about half an hour), validated every 1.5 M frames;
# the shipped policy is this run's best.pt.
finetune: $(STAMP)
	$(PY) scripts/train.py preset=default exp_name=finetune init_from=runs/curriculum/checkpoints/best.pt \
		env.overrides.goals.resample=every_episode ppo.lr=0.00015 ppo.lr_decay=1.0 \
		collector.total_frames=3014656 logger.progress_bar=false checkpoint.every_frames=1000000 \
		checkpoint.keep_last=40 eval.every_frames=1500000

clean:
	rm -rf $(VENV) .pytest_cache
