# Tests: suites unit, format, cli, python, slow. Tests needing ../shared/scenes skip (exit 77)
# with a message when it is absent.
cmocka_dep = dependency('cmocka')
scenes_dir = meson.project_source_root() / '..' / 'shared' / 'scenes'
test_env = environment()
test_env.set('KDRT_SCENES', scenes_dir)
test_env.set('KDRT_SOURCE_ROOT', meson.project_source_root())
test_env.set('KDRT_BUILD_ROOT', meson.project_build_root())

subdir('unit')
subdir('cli')
subdir('bench')
subdir('fuzz')
subdir('python')
if is_variable('kdrender_mpi_exe')
  subdir('mpi')
endif

# meson install into a temporary prefix, then C and C++ programs built with pkg-config.
test('install', find_program('install/install_test.sh'),
  args: [meson.project_build_root(), meson.project_source_root()],
  suite: 'unit', depends: [kdrt_shared], timeout: 120, is_parallel: false)
