# EnvPool's C++ port of highway-env: num_envs envs in one process, stepped by num_threads threads.
name: envpool
num_envs: 8
num_threads: 2
