"""Pure-Python core shared by the generator, the retargeter and the UI.

Nothing in this package imports bpy: it runs in plain Python, in training and in tests.
"""
