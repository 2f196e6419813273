# The README's two commands: `make test` and `make demo`. Both create .venv when it is missing or older than
# the dependency files. Every pinned dependency is installed in ONE pip call (see requirements.txt).
PY := .venv/bin/python
STAMP := .venv/.installed

.PHONY: setup test demo clean

setup: $(STAMP)

$(STAMP): pyproject.toml requirements.txt
	python3 -m venv .venv
	$(PY) -m pip install --disable-pip-version-check -q -r requirements.txt -e .
	touch $(STAMP)

test: $(STAMP)
	$(PY) -m pytest -n 2 --dist loadfile -q

demo: $(STAMP)
	.venv/bin/flexbench benchmark

clean:
	rm -rf .venv runs
