"""Offline assembly planning: sequence, grasps, IK, motion, fixtures."""
