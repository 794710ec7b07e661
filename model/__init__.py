"""The text-to-keypoint generator (HLC + RTP + KALS). bpy-free: it trains outside Blender.
The text planner, lexicon and joins are in planner/ (one floor above)."""
