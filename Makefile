# Both targets create .venv if missing and install the pinned project into it (idempotent),
# every package at the exact version constraints.txt locks (what CI tested).
PY := .venv/bin/python
STAMP := .venv/.installed-$(shell cat pyproject.toml constraints.txt | sha1sum | cut -c1-12)
# make test runs the suite once, in a random order (pytest-randomly) drawn from SEED, which it
# prints: `make test SEED=N` reruns that order; pytest without make runs in a random order too
# (-p no:randomly for the file order).
ifndef SEED
SEED := $(shell od -An -N4 -tu4 /dev/urandom | tr -d ' ')
endif
PYTEST_ARGS ?=

.PHONY: demo test test-slow lint lock bench clean-venv

$(STAMP): pyproject.toml constraints.txt
	@test -x $(PY) || python3 -m venv .venv
	$(PY) -m pip install -q -c constraints.txt --upgrade pip
	$(PY) -m pip install -q -c constraints.txt -e '.[dev]'
	@rm -f .venv/.installed-*; touch $(STAMP)

demo: $(STAMP)
	.venv/bin/activerir demo --out demo_out

test: $(STAMP)
	.venv/bin/ruff check src tests
	@echo "make test: the tests in a random order, seed $(SEED) (make test SEED=$(SEED) repeats it)"
	$(PY) -m pytest -q -p randomly --randomly-seed=$(SEED) $(PYTEST_ARGS)

test-slow: $(STAMP)
	$(PY) -m pytest -q -m slow $(PYTEST_ARGS)

lint: $(STAMP)
	.venv/bin/ruff check src tests
	.venv/bin/mypy src

# Regenerate the lock from what .venv holds now: after changing a pin in pyproject.toml,
# install it without the lock (.venv/bin/pip install -e '.[dev]'), run make test, then make lock.
lock:
	@test -x $(PY) || { echo "make lock: no .venv; run make test first"; exit 1; }
	@{ sed -n '/^#/p' constraints.txt; $(PY) -m pip freeze --all --exclude-editable \
	   | grep -v -i '^activerir[= @]'; } > constraints.txt.new
	@mv constraints.txt.new constraints.txt
	@echo "constraints.txt: $$(grep -vc '^#' constraints.txt) packages"

clean-venv:
	rm -rf .venv
