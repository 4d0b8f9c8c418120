# Distributed rendering over MPI (option 'mpi'): a helper library on the public API and the
# kdrender-mpi tool. libkdrt itself never links MPI.
mpi_dep = dependency('mpi', language: 'c', required: get_option('mpi'))
if mpi_dep.found()
  kdrt_mpi_lib = static_library('kdrt_mpi', 'kdrt_mpi.c',
    dependencies: [kdrt_dep, mpi_dep, openmp_dep, thread_dep])
  kdrt_mpi_dep = declare_dependency(link_with: kdrt_mpi_lib,
    include_directories: include_directories('.'),
    dependencies: [kdrt_dep, mpi_dep, openmp_dep, thread_dep])
  kdrender_mpi_exe = executable('kdrender-mpi', ['kdrender_mpi.c', '../cli.c', '../view_opts.c'],
    dependencies: [kdrt_mpi_dep, m_dep],
    install: true)
endif
