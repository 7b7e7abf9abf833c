.PHONY: help check lint typecheck test-fast test tune paper clean-numba

FAST_TESTS = not slow and not ray and not vcan and not browser and not notebook

help:  ## this list
	@grep -E '^[a-z-]+:.*## ' $(MAKEFILE_LIST) | sed 's/:.*## /\t/'

check: lint typecheck test-fast  ## daily work: ruff, mypy and the fast host tests (about 3 min, warm numba cache)

lint:  ## ruff (pyproject.toml [tool.ruff])
	python -m ruff check .

typecheck:  ## mypy (pyproject.toml [tool.mypy])
	python -m mypy

test-fast:  ## host tests not marked slow / ray / vcan / browser / notebook, on all cores
	python -m pytest -q -m "$(FAST_TESTS)" -n auto --dist loadgroup -p no:cacheprovider

test:  ## the whole test suite (installs what is missing)
	bash tests/run

tune:  ## the main job: NSGA-II tuning on the simulated valve
	mptsc tune configs/valve_sim.toml

paper:  ## the paper's linear benchmark
	mptsc paper

clean-numba:  ## delete numba's cache (after a kernel edit: the cache does not see inlined callees change)
	find . -path ./.git -prune -o \( -name '*.nbi' -o -name '*.nbc' \) -print0 | xargs -0 rm -f
	rm -rf /tmp/mptsc-numba-cache
