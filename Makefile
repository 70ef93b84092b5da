# The two commands a newcomer needs. Both create or reuse .venv (Python >= 3.12) and install what they need.
.PHONY: demo test

## Run the main job on the simulated SO-101 (twin + servo model), writing outputs/demo/.
demo:
	@scripts/in_venv.sh lerobot-tear demo

## Run the whole test suite: two pytest-xdist workers, then the `realtime` tests alone (tests/conftest.py says how and why).
test:
	@scripts/in_venv.sh python -m pytest -n 2 --dist=loadgroup --no-loadscope-reorder -m "not realtime"; parallel=$$?; \
	  scripts/in_venv.sh python -m pytest -m realtime && exit $$parallel
