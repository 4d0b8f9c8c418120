# pytest over bindings/python (suite 'python'). The runner exits 77 (skip) with a message when
# numpy or pytest is missing; the configure-time check below only reports it early.
if get_option('python')
  python3 = find_program('python3', required: false)
  if python3.found()
    py_check = run_command(python3, '-c', 'import numpy, pytest', check: false)
    if py_check.returncode() != 0
      message('Python tests will be skipped: @0@ lacks numpy or pytest'.format(python3.full_path()))
    endif
    py_env = environment()
    py_env.set('KDRT_SCENES', scenes_dir)
    py_env.set('KDRT_SOURCE_ROOT', meson.project_source_root())
    py_env.set('KDRT_BUILD_ROOT', meson.project_build_root())
    py_env.set('KDRT_LIBRARY', kdrt_shared.full_path())
    py_env.set('PYTHONPATH', meson.project_source_root() / 'bindings' / 'python')
    py_env.set('PYTHONDONTWRITEBYTECODE', '1')
    test('python', python3, args: [files('run_tests.py')], env: py_env, suite: 'python',
      depends: kdrt_shared, timeout: 600)
  endif
endif
