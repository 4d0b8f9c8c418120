# The libFuzzer harnesses, replayed without libFuzzer (replay.c) over the checked-in regressions,
# the golden files and the test data, so that they build and pass in every build; fuzzing itself
# is scripts/fuzz.sh (make fuzz).
src = meson.project_source_root()
fuzz_inputs = {
  'obj': [src / 'tests/fuzz/regressions/*.obj*', src / 'tests/data/obj/*.obj', src / 'scenes/*.obj'],
  'mtl': [src / 'tests/data/obj/*.mtl', src / 'scenes/*.mtl', src / 'tests/fuzz/regressions/*.mtl'],
  'kdtree': [src / 'tests/fuzz/regressions/*.kdtree', src / 'tests/golden/*.kdtree'],
}
replay_sh = find_program('replay.sh')
foreach target, patterns : fuzz_inputs
  exe = executable('fuzz_replay_' + target, 'fuzz_' + target + '.c', 'replay.c',
    dependencies: [kdrt_internal_dep, xxhash_dep],
    include_directories: [inc_public, inc_lib],
    c_args: ['-D_GNU_SOURCE'])
  test('fuzz-replay-' + target, replay_sh, args: [exe] + patterns, suite: 'unit', timeout: 300)
endforeach
