# Command-line tools: thin main()s over the public header only.
# view_opts.c: the camera, light, material and render flags kdrender, kdview and kdrender-mpi share.
tool_sources = {'kdbuild': ['kdbuild.c', 'cli.c'], 'kdrender': ['kdrender.c', 'cli.c', 'view_opts.c']}
foreach t : ['kdbuild', 'kdrender']
  exe = executable(t, tool_sources[t],
    dependencies: [kdrt_dep, m_dep, stb_dep],
    install: true)
  set_variable(t + '_exe', exe)
endforeach

# kdrender-mpi (option 'mpi'): only when MPI is found.
if not get_option('mpi').disabled()
  subdir('mpi')
endif

# kdview: the interactive viewer, only with GLFW and OpenGL (option 'viewer').
glfw_dep = dependency('glfw3', required: get_option('viewer'))
gl_dep = dependency('gl', required: get_option('viewer'))
if glfw_dep.found() and gl_dep.found() and not get_option('viewer').disabled()
  kdview_exe = executable('kdview', ['kdview.c', 'cli.c', 'view_opts.c'],
    dependencies: [kdrt_dep, m_dep, thread_dep, glfw_dep, gl_dep],
    install: true)
endif
