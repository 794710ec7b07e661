"""The text-to-keypoint generator (HLC + RTP + KALS). bpy-free: it trains outside Blender."""
