# Command-line tests of kdbuild (suite 'cli'), the golden-file generator, and the slow variant of
# test_format (suite 'slow': the round trip also on dragon-400k, showcase and dragon-1600k).
make_golden = executable('make_golden', '../golden/make_golden.c',
  dependencies: [kdrt_internal_dep],
  include_directories: [inc_public, inc_lib])
test('golden-repro', find_program('sh'),
  args: [files('test_golden_repro.sh'), make_golden, meson.project_source_root() / 'tests' / 'golden',
         scenes_dir / 'cornell-box' / 'CornellBox-Original.obj'],
  suite: 'cli', env: test_env, timeout: 120)

test('format-slow', executable('test_format_slow', ['../unit/test_format.c', '../unit/testutil.c'],
    c_args: ['-DKDRT_FORMAT_SLOW'],
    dependencies: [kdrt_internal_dep, cmocka_dep],
    include_directories: [inc_public, inc_lib]),
  suite: 'slow', env: test_env, timeout: 1800)

if is_variable('kdbuild_exe')
  enospc_shim = shared_module('enospc_shim', 'enospc_shim.c',
    dependencies: cc.find_library('dl', required: false))
  test('kdbuild', find_program('sh'),
    args: [files('test_kdbuild.sh'), kdbuild_exe, enospc_shim,
           meson.project_source_root() / 'tests' / 'golden'],
    depends: [enospc_shim],
    suite: 'cli', env: test_env, timeout: 300)
endif

if is_variable('kdrender_exe')
  test('kdrender', find_program('sh'),
    args: [files('test_kdrender.sh'), kdrender_exe,
           is_variable('kdbuild_exe') ? kdbuild_exe.full_path() : 'none',
           meson.project_source_root() / 'scenes' / 'demo.obj'],
    depends: is_variable('kdbuild_exe') ? [kdbuild_exe] : [],
    suite: 'cli', env: test_env, timeout: 300)
endif

# test_stress with the full 10,000 start / move / cancel / restart cycles per thread count.
stress_env = environment({'KDRT_SCENES': scenes_dir, 'KDRT_SOURCE_ROOT': meson.project_source_root(),
                          'KDRT_STRESS_CYCLES': '10000'})
test('stress-slow', executable('test_stress_slow', ['../unit/test_stress.c', '../unit/testutil.c'],
    dependencies: [kdrt_internal_dep, cmocka_dep],
    include_directories: [inc_public, inc_lib]),
  suite: 'slow', env: stress_env, timeout: 1800)

# The bad-input table through kdrender and kdbuild (docs/bad-input.md).
if is_variable('kdrender_exe') and is_variable('kdbuild_exe')
  test('badinput-cli', find_program('sh'),
    args: [files('test_badinput_cli.sh'), kdrender_exe, kdbuild_exe, enospc_shim],
    suite: 'cli', env: test_env, timeout: 300)
endif

# kdview under Xvfb (exits 77, skipped, without xvfb-run or an OpenGL window).
if is_variable('kdview_exe')
  test('kdview', find_program('sh'),
    args: [files('test_kdview.sh'), kdview_exe,
           meson.project_source_root() / 'tests' / 'data' / 'obj' / 'l-shape.obj'],
    suite: 'cli', env: test_env, timeout: 600)
endif
