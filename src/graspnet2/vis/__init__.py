"""Visualisation: gripper outlines (pure numpy) and rerun logging of objects, grasps, scenes."""
