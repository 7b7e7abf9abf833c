.PHONY: test tune paper

test:  ## the whole test suite (installs what is missing)
	bash tests/run

tune:  ## the main job: NSGA-II tuning on the simulated valve
	mptsc tune configs/valve_sim.toml

paper:
	mptsc paper
