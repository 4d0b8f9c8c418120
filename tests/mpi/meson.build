# Distributed rendering (suite 'mpi'): kdrender-mpi under mpirun --oversubscribe -np 3.
# The script skips (77) when mpirun is missing.
if is_variable('kdrender_mpi_exe') and is_variable('kdrender_exe') and is_variable('kdbuild_exe')
  test('mpi', find_program('sh'),
    args: [files('test_mpi.sh'), kdrender_mpi_exe, kdrender_exe, kdbuild_exe,
           meson.project_source_root() / 'scenes' / 'demo.obj',
           meson.project_source_root() / 'bindings' / 'python' / 'examples' / 'mpi_frames.py',
           kdrt_shared.full_path()],
    depends: [kdrt_shared],
    suite: 'mpi', env: test_env, timeout: 300, is_parallel: false)
endif
