# tprl: the two commands a new user needs are `make study` and `make test`.
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.tprl-installed
OUT    ?= out

.PHONY: study benchmark geodesics-check figures test test-all bench bench-scale bench-recognition setup clean

$(STAMP): pyproject.toml tools/setup.sh
	bash tools/setup.sh
	touch $(STAMP)

setup: $(STAMP)

## The main job: the paper's 30-face study on the built-in synthetic faces (Fig. 3, Fig. 4, report).
study: $(STAMP)
	$(VENV)/bin/tprl study --config experiments/configs/study_synthetic.toml --out $(OUT)/paper

## The recognition benchmark of the README: built-in and Surrey faces, 100 subjects, intensities 2 and 4.
benchmark: $(STAMP)
	$(VENV)/bin/tprl benchmark --config experiments/configs/benchmark_synthetic.toml --jobs 2 --out $(OUT)/benchmark_synthetic
	$(VENV)/bin/tprl benchmark --config experiments/configs/benchmark_sfm.toml --jobs 2 --out $(OUT)/benchmark_sfm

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
