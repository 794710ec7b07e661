"""Evaluation: numpy metrics (DTW-MJE, FGD, Jerk, KVR, RAS, HSIC, BLEU/ROUGE-L), the FGD motion
autoencoder, retrieval back-translation, the channel-swap check and the timing of generators."""
