"""The insertion core shared by every insertion task (``FMBPegInsert-v1``, ``AssemblyStep-v1``, ``Assembly-v1``).

- :mod:`.core`: :class:`InsertionCore`, the state and laws of one held-part insertion per env (pure tensors);
- :mod:`.arms`: :class:`ArmDriver`, tool targets to joint targets, placement, the reach screen;
- :mod:`.sampling`: seeded random streams and draws;
- :mod:`.env`: :class:`InsertionEnv`, the ``BaseEnv`` wiring of the two for single-insertion tasks;
- :mod:`.interface`: :class:`InsertionTask`, what wrappers and controllers rely on.
"""
