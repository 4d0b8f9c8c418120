# Convenience wrapper around meson. `make demo` builds and runs the main job on the bundled scene,
# `make test` runs every test suite. Both install the Debian packages they need when missing.
BUILD ?= build
MESON_FLAGS ?=

.PHONY: all deps demo test bench bench-quick fuzz clean sanitize tsan

all: $(BUILD)/build.ninja
	ninja -C $(BUILD)

deps:
	@scripts/install-deps.sh

$(BUILD)/build.ninja:
	@scripts/install-deps.sh
	meson setup $(BUILD) $(MESON_FLAGS)

demo: all
	@scripts/demo.sh $(BUILD)

test: all
	meson test -C $(BUILD) --print-errorlogs

# AddressSanitizer + UndefinedBehaviorSanitizer over the unit, cli and mpi suites (the slow suite
# is left out for time), then the Python suite with libasan preloaded into the interpreter (leak
# checking off there: CPython's own allocations). verify_asan_link_order=0 lets the disk-full test
# preload its ENOSPC shim.
sanitize:
	@scripts/install-deps.sh
	[ -f build-asan/build.ninja ] || meson setup build-asan -Dbuildtype=debug -Db_sanitize=address,undefined -Db_lundef=false
	ninja -C build-asan
	ASAN_OPTIONS=detect_leaks=1:verify_asan_link_order=0 UBSAN_OPTIONS=halt_on_error=1:print_stacktrace=1 \
		meson test -C build-asan --print-errorlogs --no-suite slow --no-suite python --timeout-multiplier 4
	LD_PRELOAD="$$(cc -print-file-name=libasan.so) $$(cc -print-file-name=libubsan.so)" \
		ASAN_OPTIONS=detect_leaks=0:verify_asan_link_order=0 UBSAN_OPTIONS=halt_on_error=1:print_stacktrace=1 \
		meson test -C build-asan --print-errorlogs --suite python --timeout-multiplier 4

# ThreadSanitizer over the threaded tests (see docs/bad-input.md for the OpenMP caveat).
tsan:
	@scripts/install-deps.sh
	[ -f build-tsan/build.ninja ] || CC=clang-14 CXX=clang++-14 meson setup build-tsan -Dbuildtype=debug -Db_sanitize=thread -Db_lundef=false -Dpython=false
	ninja -C build-tsan
	TSAN_OPTIONS="halt_on_error=1 suppressions=$(CURDIR)/scripts/tsan.supp" OMP_TOOL_LIBRARIES=/usr/lib/llvm-14/lib/libarcher.so \
		KDRT_STRESS_CYCLES=300 meson test -C build-tsan --print-errorlogs job stress --timeout-multiplier 4

# Fuzz each input reader for FUZZ_TIME seconds (default 60) with libFuzzer.
fuzz:
	@scripts/install-deps.sh
	scripts/fuzz.sh

# The benchmark suite (<= 15 min; bench-quick <= 2 min): bench/results/*.json, charts, BENCHMARKS.md.
bench:
	@scripts/install-deps.sh
	python3 bench/run.py

bench-quick:
	@scripts/install-deps.sh
	python3 bench/run.py --quick

clean:
	rm -rf $(BUILD) build-asan
