"""Keypoint file I/O: every reader returns canonical-frame `KeypointSequence`s."""
