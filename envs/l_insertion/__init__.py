"""The L-insertion task (paper Fig. 3): a UR3e inserts an L-shaped part into its fixture.

``scene.py`` is the cell (:class:`~hybrid_assembly.envs.l_insertion.scene.SceneConfig`),
``task.py`` the task as registered (default config, ``ROBUST`` uncertainty); the env is the
task-neutral :mod:`hybrid_assembly.envs.insertion`."""
