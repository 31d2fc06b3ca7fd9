# The two commands a fresh machine needs:  make demo  (the main job)  and  make test  (the tests).
# Both set everything up first (Debian packages, .venv, the package) when it is missing.
VENV  := .venv
STAMP := $(VENV)/.leafweave-installed

.PHONY: demo test setup bench clean

$(STAMP): pyproject.toml scripts/setup.sh
	bash scripts/setup.sh
	touch $(STAMP)

setup: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/rig demo

test: $(STAMP)
	$(VENV)/bin/python -m pytest -q

bench: $(STAMP)
	for b in bench/*.py; do $(VENV)/bin/python $$b || exit 1; done

clean:
	rm -rf $(VENV) demo_out .pytest_cache
