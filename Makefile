# Both targets create .venv if missing and install the pinned project into it (idempotent).
PY := .venv/bin/python
STAMP := .venv/.installed-$(shell sha1sum pyproject.toml | cut -c1-12)

.PHONY: demo test test-slow lint bench clean-venv

$(STAMP): pyproject.toml
	@test -x $(PY) || python3 -m venv .venv
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[dev]'
	@rm -f .venv/.installed-*; touch $(STAMP)

demo: $(STAMP)
	.venv/bin/activerir demo --out demo_out

test: $(STAMP)
	.venv/bin/ruff check src tests
	$(PY) -m pytest -q

test-slow: $(STAMP)
	$(PY) -m pytest -q -m slow

lint: $(STAMP)
	.venv/bin/ruff check src tests
	.venv/bin/mypy src

clean-venv:
	rm -rf .venv
