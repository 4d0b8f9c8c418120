# Convenience wrapper around meson. `make demo` builds and runs the main job on the bundled scene,
# `make test` runs every test suite. Both install the Debian packages they need when missing.
BUILD ?= build
MESON_FLAGS ?=

.PHONY: all deps demo test bench clean sanitize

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

sanitize:
	@scripts/install-deps.sh
	[ -f build-asan/build.ninja ] || meson setup build-asan -Dbuildtype=debug -Db_sanitize=address,undefined -Db_lundef=false
	ninja -C build-asan
	ASAN_OPTIONS=detect_leaks=1 UBSAN_OPTIONS=halt_on_error=1:print_stacktrace=1 meson test -C build-asan --print-errorlogs

clean:
	rm -rf $(BUILD) build-asan
