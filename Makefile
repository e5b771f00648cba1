# Every target creates and reuses .venv on its own.
PY      ?= python3
VENV    := .venv
VPY     := $(VENV)/bin/python
STAMP   := $(VENV)/.installed

.PHONY: setup train test test-slow bench clean figures

$(STAMP): pyproject.toml
	test -x $(VPY) || $(PY) -m venv $(VENV)
	$(VPY) -m pip install --quiet --upgrade pip
	$(VPY) -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

setup: $(STAMP)

train: $(STAMP)
	$(VPY) recipes/dqn_train.py $(ARGS)

# make test: the default suite (not the slow marker), at most 5 minutes on 2 CPU cores; it prints
# its 15 slowest tests. make test-slow: the long checks (learning checks, subprocess sweeps, compile).
test: $(STAMP)
	$(VPY) -m pytest -q --durations=15 $(ARGS)

test-slow: $(STAMP)
	$(VPY) -m pytest -q -m slow --durations=15 $(ARGS)

bench: $(STAMP)
	$(VPY) recipes/bench_env.py $(ARGS)

clean:
	rm -rf $(VENV) outputs multirun

# Every paper figure and the loss ablation at full fidelity (defaults of configs/recipe/*.yaml).
# Trained checkpoints are cached in outputs/figures/cache and shared between figures (a recipe
# waits for another that is training the same entry, so `make -j2 figures` is safe);
# the outputs land in outputs/figures/<recipe>/full/. ARGS are passed to every recipe.
FIGURES := fig2a_coverage_vs_range fig2b_reward_vs_epoch fig2c_trajectory fig3a_convergence_vs_sampling \
           fig3c_uav_speed fig3b_learning_rate ablation_losses
figures: $(FIGURES:%=figure-%)
figure-%: $(STAMP)
	$(VPY) recipes/$*.py hydra.run.dir=outputs/figures/$*/full $(ARGS)
