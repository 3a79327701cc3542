# make demo: train the default SiamFC on synthetic pairs, export to ONNX, track a clip, evaluate.
# make test: the test suite.
# Both create .venv on first use (scripts/setup_env.sh) and are fast afterwards.
PY := .venv/bin/python

.PHONY: env demo test bench clean

env:
	@bash scripts/setup_env.sh

demo: env
	$(PY) scripts/demo.py

test: env
	$(PY) -m pytest -q

bench: env
	$(PY) scripts/bench_runtime.py

clean:
	rm -rf runs outputs exported/*/
