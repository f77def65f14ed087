"""Demonstrations made or brought in: training SAC experts and recording their episodes
(`collect`), and converting other formats - the paper's tensors, Minari, .npz (`importers`).
They train with the shared loop, so this part sits above runs/ and train/."""
