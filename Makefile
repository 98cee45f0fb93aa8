# make demo | make test | make lint — each creates .venv on first use.
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp
# The kernels compiled ahead of time, rebuilt when their sources change (numba.pycc).
KERNELS_STAMP := $(VENV)/.kernels-stamp
KERNEL_SOURCES := $(wildcard trajectory_ik/core/kernels/*.py)

# Every ROS process started from here stays on this machine and in a domain of its own.
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
DOMAIN_ID := $(shell echo $$(( ($$$$ % 90) + 100 )))

.PHONY: venv demo test lint fuzz soak bench clean

venv: $(STAMP) $(KERNELS_STAMP)

$(STAMP): requirements.txt setup.py setup.cfg package.xml
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check -r requirements.txt
	$(PY) -m pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation -e .
	@# setup.cfg puts the executables where `ros2 run` looks (lib/trajectory_ik); link them onto PATH too.
	@for exe in ik_controller arm_sim arm_view; do ln -sf ../lib/trajectory_ik/$$exe $(VENV)/bin/$$exe; done
	@touch $@

$(KERNELS_STAMP): $(STAMP) $(KERNEL_SOURCES)
	@# pip's editable install builds them too: rebuild only where that one is missing or stale.
	@$(PY) -c 'import sys; from trajectory_ik.core.kernels import jit; sys.exit(jit.BACKEND != "aot")' \
		|| $(PY) -m trajectory_ik.core.kernels.aot_build || echo "(the kernels run through Numba's JIT)"
	@touch $@

demo: venv
	ROS_DOMAIN_ID=$(DOMAIN_ID) $(PY) -m trajectory_ik.demo --output demo_output

test: venv
	ROS_DOMAIN_ID=$(DOMAIN_ID) $(PY) -m pytest -q -rfEs -n 2 --dist loadgroup test

fuzz: venv
	ROS_DOMAIN_ID=$(DOMAIN_ID) FUZZ_EXAMPLES=$${FUZZ_EXAMPLES:-100000} FUZZ_RANDOM=1 \
		$(PY) -m pytest -q -s test/test_fuzz.py

soak: venv
	ROS_DOMAIN_ID=$(DOMAIN_ID) $(PY) scripts/soak.py --seconds $${SOAK_SECONDS:-600}

bench: venv
	$(PY) -m pip install --quiet --disable-pip-version-check -r bench/requirements.txt
	ROS_DOMAIN_ID=$(DOMAIN_ID) $(PY) bench/run_all.py --output bench_output
	ROS_DOMAIN_ID=$(DOMAIN_ID) $(PY) bench/pliant_lcp_study.py --output bench_output

lint: venv
	$(PY) -m pytest -q test/test_lint.py

clean:
	rm -rf $(VENV) build install log demo_output bench_output *.egg-info
