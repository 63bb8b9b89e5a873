# tprl: the two commands a new user needs are `make study` and `make test`.
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.tprl-installed
OUT    ?= out
# worker processes of the study (describing the faces, the distance matrices); the numbers do not depend on it
JOBS   ?= 2

.PHONY: study benchmark builtin-weights weights benchmark-curves benchmark-raw bench-matching bench-landmarks geodesics-check figures test test-all bench bench-scale bench-recognition setup clean

$(STAMP): pyproject.toml tools/setup.sh
	bash tools/setup.sh
	touch $(STAMP)

setup: $(STAMP)

# numpy's and OpenBLAS's AVX-512 kernels round a few values (power, exp, a least-squares fit) the other
# way in the last bit, and the built-in faces' triangulation follows the last bit, so the study's numbers
# differed between AVX2 and AVX-512 machines. On an x86-64 machine with AVX2 and FMA, `make study` runs
# with the AVX2 kernels: the same numbers on both (README, "The same numbers on another machine").
# numpy's names since 2.4, then those before it (numpy skips the names it does not know, with an
# ImportWarning Python hides); MKL_CBWR for a numpy built with MKL (untested: this venv's uses OpenBLAS).
AVX2_KERNELS := $(shell grep -qw avx2 /proc/cpuinfo 2>/dev/null && grep -qw fma /proc/cpuinfo && echo \
	NPY_DISABLE_CPU_FEATURES=\"X86_V4 AVX512_ICL AVX512_SPR AVX512F AVX512CD AVX512_KNL AVX512_KNM AVX512_SKX \
	AVX512_CLX AVX512_CNL\" OPENBLAS_CORETYPE=Haswell MKL_CBWR=AVX2)

## The main job: the paper's 30-face study on the built-in synthetic faces (Fig. 3, Fig. 4, report).
study: $(STAMP)
	$(AVX2_KERNELS) $(VENV)/bin/tprl study --config experiments/configs/study_synthetic.toml --jobs $(JOBS) --out $(OUT)/paper

## The recognition benchmark of the README: built-in and Surrey faces, 100 subjects, intensities 2 and 4.
benchmark: $(STAMP)
	$(VENV)/bin/tprl benchmark --config experiments/configs/benchmark_synthetic.toml --jobs 2 --out $(OUT)/benchmark_synthetic
	$(VENV)/bin/tprl benchmark --config experiments/configs/benchmark_sfm.toml --jobs 2 --out $(OUT)/benchmark_sfm

## Curve weights learned on training populations (seed 100, other subjects than any benchmark's), for the curve matchers.
## Those of the built-in faces are shipped (tprl/data/weights/builtin.npz, --weights builtin): builtin-weights refits them
## (about 6 min on two cores; with the AVX2 kernels, as make study: the built-in faces follow the last bit of numpy's
## kernels); weights fits those of the Surrey faces.
TRAIN := --seed 100 --subjects 30 --expressions NE,AN,DI,FE,HA,SA,SU --intensity 2,4 --jobs 2
builtin-weights: $(STAMP)
	$(AVX2_KERNELS) $(VENV)/bin/tprl fit-weights --source synthetic $(TRAIN) --out tprl/data/weights/builtin.npz

weights: $(STAMP)
	$(VENV)/bin/tprl fit-weights --source sfm $(TRAIN) --out results/weights/sfm_seed100.npz

## Issue 12's evaluation: the curve matchers on the recognition benchmark, weights from the other population.
benchmark-curves: weights
	$(VENV)/bin/tprl benchmark --config experiments/configs/benchmark_curves_sfm.toml --jobs 2 --out $(OUT)/benchmark_curves_sfm
	$(VENV)/bin/tprl benchmark --config experiments/configs/benchmark_curves_synthetic.toml --jobs 2 --out $(OUT)/benchmark_curves_synthetic
	$(PY) experiments/paper_seeds.py --source sfm --seeds 0-9 --weights builtin --jobs 2 --out $(OUT)/paper_seeds_sfm

## The speed of the curve matchers on the 30 faces of the paper's protocol (prints a table).
bench-matching: $(STAMP)
	$(PY) benchmarks/bench_matching.py

## Issue 13: landmark detection accuracy and speed; raw scans on the recognition benchmark.
bench-landmarks: $(STAMP)
	$(PY) benchmarks/bench_landmarks.py

benchmark-raw: $(STAMP)
	$(VENV)/bin/tprl benchmark --config experiments/configs/benchmark_raw_scans.toml --jobs 2 --out $(OUT)/benchmark_raw_scans

## The geodesics cross-check on the built-in surfaces with known geodesics.
geodesics-check: $(STAMP)
	@mkdir -p $(OUT)
	$(VENV)/bin/tprl geodesics-check --builtin sphere --json $(OUT)/geodesics_sphere.json
	$(VENV)/bin/tprl geodesics-check --builtin disk --json $(OUT)/geodesics_disk.json

## The README's pictures (docs/images/): a face's potentials and 3PRL description, and the study's Fig. 3 and 4.
figures: $(STAMP)
	$(PY) tools/make_figures.py --out docs/images

## The test suite (without the tests marked slow).
test: $(STAMP)
	$(PY) -m pytest -m "not slow" --doctest-modules tprl tests

## Everything, slow tests included.
test-all: $(STAMP)
	$(PY) -m pytest --doctest-modules tprl tests

## Speed figures (not tests): prints tables (about 5 min).
bench: $(STAMP)
	$(PY) benchmarks/bench_foundation.py
	$(PY) benchmarks/bench_describe.py
	$(PY) benchmarks/bench_study.py
	$(PY) benchmarks/bench_pairwise.py

## Database scale: throughput, pairs/s per metric, the full protocol at 100, 500 and 2,500 scans (about 30 min).
bench-scale: $(STAMP)
	$(PY) benchmarks/bench_scale.py

## The recognition benchmark at size: 100 subjects x 7 scans, identification protocol (about 25 min).
bench-recognition: $(STAMP)
	$(PY) benchmarks/bench_recognition.py

clean:
	rm -rf $(VENV) $(OUT) .pytest_cache
