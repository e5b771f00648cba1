# Every target creates and reuses .venv on its own.
PY      ?= python3
VENV    := .venv
VPY     := $(VENV)/bin/python
STAMP   := $(VENV)/.installed

.PHONY: setup train test test-slow bench clean

$(STAMP): pyproject.toml
	test -x $(VPY) || $(PY) -m venv $(VENV)
	$(VPY) -m pip install --quiet --upgrade pip
	$(VPY) -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

setup: $(STAMP)

train: $(STAMP)
	$(VPY) recipes/dqn_train.py $(ARGS)

test: $(STAMP)
	$(VPY) -m pytest -q $(ARGS)

test-slow: $(STAMP)
	$(VPY) -m pytest -q -m slow $(ARGS)

bench: $(STAMP)
	$(VPY) recipes/bench_env.py $(ARGS)

clean:
	rm -rf $(VENV) outputs multirun
