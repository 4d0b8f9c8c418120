# cmocka unit tests. Each links the static internal build of lib/.
unit_tests = {
  'status': ['test_status.c'],
  'scene': ['test_scene.c', 'testutil.c'],
  'obj': ['test_obj.c', 'testutil.c'],
  'build': ['test_build.c', 'testutil.c'],
  'traverse': ['test_traverse.c', 'testutil.c'],
  'format': ['test_format.c', 'testutil.c'],
  'camera': ['test_camera.c', 'testutil.c'],
  'render': ['test_render.c', 'testutil.c'],
  'badinput': ['test_badinput.c', 'testutil.c'],
  'stress': ['test_stress.c', 'testutil.c'],
  'job': ['test_job.c', 'testutil.c'],
}
foreach name, srcs : unit_tests
  exe = executable('test_' + name, srcs,
    dependencies: [kdrt_internal_dep, cmocka_dep],
    include_directories: [inc_public, inc_lib])
  test(name, exe, suite: 'unit', env: test_env, timeout: 300)
endforeach

# The header compiles as C++ and links against the shared library.
test('header_cpp', executable('test_header_cpp', 'test_header_cpp.cpp', dependencies: kdrt_dep),
  suite: 'unit')
# Exported symbols == KDRT_API declarations == version script.
test('exports', find_program('check_exports.sh'),
  args: [kdrt_shared, meson.project_source_root() / 'include' / 'kdrt.h', mapfile],
  suite: 'unit')
