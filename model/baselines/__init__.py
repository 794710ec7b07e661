"""Baselines with the Generator's `generate(text, ...) -> KeypointSequence` interface:
a Progressive-Transformers-style autoregressive regressor and nearest-neighbour retrieval."""
