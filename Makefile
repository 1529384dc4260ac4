# Two commands on a fresh clone: `make demo` and `make test`. Each creates .venv on first use.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
LOG    := $(VENV)/install.log
OUT    ?= out/demo
# AMT_SKIP_VM=1 (`make test AMT_SKIP_VM=1`): no VM packages are checked or installed and the VM
# test is reported SKIPPED, so the vcan tests do not run; for developers without root, on purpose.
AMT_SKIP_VM ?=
export AMT_SKIP_VM

.PHONY: demo test test-fast bench venv clean vm-host-packages

venv: $(STAMP)

# pip's and setuptools' output goes to the log: a newcomer sees one line, or the log's tail
# when the install fails.
$(STAMP): pyproject.toml
	@echo "make: installing the project and its test tools into $(VENV) (log: $(LOG))"
	@mkdir -p $(VENV) && rm -f $(STAMP)
	@{ $(PYTHON) -m venv $(VENV) \
	   && $(PY) -m pip install --upgrade pip \
	   && $(PY) -m pip install -e '.[test]'; } </dev/null >$(LOG) 2>&1 \
	 || { tail -n 25 $(LOG) >&2; echo "make: installing into $(VENV) failed: the end of $(LOG) is above" >&2; exit 1; }
	@touch $(STAMP)

demo: $(STAMP)
	@$(PY) -m hil.cli.demo --out $(OUT)

# The VM's Debian packages first: a machine that lacks them and cannot install them fails here,
# in one line with the command to run, before the venv is built.
vm-host-packages:
ifeq ($(AMT_SKIP_VM),1)
	@echo "make: AMT_SKIP_VM=1: the VM's packages are not checked and the vcan tests will be SKIPPED"
else
	@bash .ci/vm-host-packages
endif

test: vm-host-packages $(STAMP)
	$(PY) -m pytest -q

# The developer's loop: no VM, no campaigns or node processes (`slow`), no benchmarks, no fresh
# compiles for the IR tests, a tenth of the property tests' examples; on a warm numba cache (a
# first `make test-fast` or `make test` fills it). `make test` is the whole suite, and what CI runs.
test-fast: $(STAMP)
	AMT_SKIP_VM=1 HYPOTHESIS_PROFILE=fast $(PY) -m pytest -q -p no:benchmark -m "not slow and not vcan and not fresh_compile"

bench: $(STAMP)
	$(PY) -m pytest bench -q --benchmark-only --benchmark-columns=min,median,mean,max,rounds

clean:
	rm -rf $(VENV) out .pytest_cache .benchmarks
