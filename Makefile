# Two commands do all set-up on a fresh machine:
#   make demo   -- run the main job end to end on the bundled sample data
#   make test   -- lint and run the test suite
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
OUT := out/demo

.PHONY: install demo test lint format bench clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	# torch first and pinned: the CPU build lies on disk; an unpinned torch pulls a CUDA build.
	$(BIN)/python -m pip install -q torch==2.13.0
	$(BIN)/python -m pip install -q -e '.[dev,jax]'
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	mkdir -p $(OUT)
	$(BIN)/aisfollow ingest sample_data/synthetic/ais.parquet \
		--out $(OUT)/tracks.parquet --report $(OUT)/cleaning.json
	$(BIN)/aisfollow extract $(OUT)/tracks.parquet --out $(OUT)/events.parquet \
		--summary $(OUT)/events.csv --report $(OUT)/extract.json
	$(BIN)/aisfollow fit-reward $(OUT)/events.parquet --out $(OUT)/reward.toml \
		--plot $(OUT)/timegap.png --by direction
	$(BIN)/aisfollow validate --reward $(OUT)/reward.toml --events $(OUT)/events.parquet \
		--out $(OUT)/validation
	$(BIN)/aisfollow targets $(OUT)/validation --out $(OUT)/targets

# test workers: one per core (pytest-xdist; each test file stays on one worker, so its
# module fixtures are built once); `make test TEST_WORKERS=0` runs in this process alone.
# The log ends with the 25 slowest tests (setup, call and teardown apart), to see where CI time goes
TEST_WORKERS ?= auto

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist loadfile --durations=25

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

format: $(STAMP)
	$(BIN)/ruff format .
	$(BIN)/ruff check --fix .

bench: $(STAMP)
	$(BIN)/python benchmarks/ingest.py
	$(BIN)/python benchmarks/extract.py
	$(BIN)/python benchmarks/env.py
	$(BIN)/python benchmarks/train.py
	$(BIN)/python benchmarks/scale.py --millions 1

clean:
	rm -rf $(VENV) out .pytest_cache .ruff_cache
