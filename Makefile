# make demo: train the demo tracker (pretrained backbone) on synthetic and photo pairs, export to ONNX, track a clip, evaluate.
# make test: the test suite.
# make install-check: build the wheel and run it from fresh venvs outside the checkout, with and without torch.
# make bench: per-frame latency of a bundle under onnxruntime (siamtrack-bench runtime): exported/demo (make demo
#   writes it) or BUNDLE=<folder>; with neither, a tiny SiamFC (experiment=tiny, 2 steps) is exported to
#   exported/bench_tiny first, whose timings say nothing about the demo's full-width network.
# Each creates .venv on first use (scripts/setup_env.sh) and is fast afterwards.
PY := .venv/bin/python
BUNDLE ?= $(if $(wildcard exported/demo/bundle.json),exported/demo,exported/bench_tiny)

.PHONY: env demo test install-check bench clean

env:
	@bash scripts/setup_env.sh

demo: env
	$(PY) scripts/demo.py

test: env
	$(PY) -m pytest -q

install-check: env
	bash scripts/check_install.sh

bench: env
	@if [ ! -f $(BUNDLE)/bundle.json ]; then \
	    if [ "$(BUNDLE)" != exported/bench_tiny ]; then \
	        echo "make bench: $(BUNDLE)/bundle.json not found (give BUNDLE=<an exported bundle folder>)" >&2; exit 1; \
	    fi; \
	    echo "make bench: no exported/demo (make demo writes it); exporting a tiny SiamFC to $(BUNDLE) first"; \
	    run=$$(mktemp -d) && \
	    $(PY) -m siamtrack.cli.train experiment=tiny trainer.max_steps=2 hydra.run.dir=$$run >/dev/null && \
	    $(PY) -m siamtrack.cli.export checkpoint=$$(ls $$run/checkpoints/step_*.pt | tail -n 1) output=$(BUNDLE) && \
	    rm -rf $$run || exit 1; \
	fi
	$(PY) -m siamtrack.cli.bench runtime bundle=$(BUNDLE)

# Generated bundles go; every bundle git tracks (the shipped ones) stays.
clean:
	rm -rf runs outputs build dist
	git clean -fdxq -- exported/
