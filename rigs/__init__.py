"""Rig presets (data files), rig detection, the IK retarget solver and keyframe baking."""
