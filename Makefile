# The README's two commands: `make test` and `make demo`. Both create .venv when it is missing or older than
# the dependency files. Every pinned dependency is installed in ONE pip call (see requirements.txt).
PY := .venv/bin/python
STAMP := .venv/.installed

.PHONY: setup render-deps test demo clean leaderboard leaderboard-force-space leaderboard-robots leaderboard-robots-tiny

# setup also installs the headless rendering libraries (scripts/render_deps.sh: Mesa 25 Vulkan, EGL, OSMesa) when
# they are missing; it says in one line what to install where it cannot.
setup: render-deps $(STAMP)

render-deps:
	@sh scripts/render_deps.sh

$(STAMP): pyproject.toml requirements.txt
	python3 -m venv .venv
	$(PY) -m pip install --disable-pip-version-check -q -r requirements.txt -e .
	touch $(STAMP)

test: render-deps $(STAMP)
	OPENBLAS_NUM_THREADS=1 $(PY) -m pytest -n 2 --dist loadfile -q

# ... then one robot evaluation per backend (the analytic policy through a Panda: grasp, probe, estimate, open; one
# drawer, three trials; benchmarks/robot_eval.py prints success, failure reasons and wall time).
demo: $(STAMP)
	OPENBLAS_NUM_THREADS=1 .venv/bin/flexbench benchmark
	OPENBLAS_NUM_THREADS=1 $(PY) benchmarks/robot_eval.py --robot panda --objects cabinet_s2_000 --trials 3

clean:
	rm -rf .venv runs

# The committed leaderboards: the force-space run, then the robot grid, then every table from the raw results
# (budget, measured: leaderboards/README.md). `flexbench leaderboard --results leaderboards/raw --out leaderboards`
# alone regenerates every table and plot byte for byte from the committed raw results.
leaderboard: leaderboard-force-space leaderboard-robots

# The force-space run (3 seeds; each backend as the training backend; the axis state frame; trained under matched
# and randomized physics, evaluated under matched, randomized and native, 4 trials x 3 evaluation seeds per object,
# with the random, constant and analytic baselines) and the native physics table.
leaderboard-force-space: $(STAMP)
	OPENBLAS_NUM_THREADS=1 .venv/bin/flexbench benchmark --train-backends mujoco,sapien,pybullet --frames axis \
		--seeds 3 --profile matched,randomized,native --trials 4 --eval-seeds 3 --max-train-time 120 --no-record \
		--out runs/leaderboard
	.venv/bin/flexbench profiles native-report --out leaderboards/native_physics.md
	mkdir -p leaderboards/raw
	cp runs/leaderboard/results/results_raw.csv leaderboards/raw/results_raw.csv
	.venv/bin/flexbench leaderboard --results leaderboards/raw --out leaderboards

# The robot leaderboards: the grid of leaderboards/robots_sweep.yaml (FLEX trained in force space on each backend,
# executed by Panda, UR5e and Kinova3 on every backend under every profile, with the three baselines) through
# `flexbench sweep`, which skips done cells and resumes interrupted ones, so an interrupted `make
# leaderboard-robots` picks up where it stopped. Its rows go to leaderboards/raw/robots/, which `flexbench
# leaderboard --results leaderboards/raw` reads with the force-space rows. WORKERS: pool CPUs.
WORKERS ?= 2
leaderboard-robots: $(STAMP)
	OPENBLAS_NUM_THREADS=1 .venv/bin/flexbench sweep leaderboards/robots_sweep.yaml --workers $(WORKERS)
	mkdir -p leaderboards/raw/robots
	cp runs/leaderboard_robots/results_raw.csv leaderboards/raw/robots/results_raw.csv
	.venv/bin/flexbench leaderboard --results leaderboards/raw --out leaderboards

# The tiny robot grid whose wall time leaderboards/README.md extrapolates (one robot, backend and object, 2 trials).
leaderboard-robots-tiny: $(STAMP)
	rm -rf runs/robots_tiny
	OPENBLAS_NUM_THREADS=1 /usr/bin/time -f "tiny robot grid: %e s wall" .venv/bin/flexbench sweep \
		leaderboards/robots_tiny.yaml --workers 1
