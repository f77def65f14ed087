"""The one training loop (`loop.Trainer`, algorithms.md section 1) that drives a method and SAC,
its seed-packed variant (`packed`), the agents a finished run keeps (`agents`), and the optional
trackers (`tracking`: TensorBoard, Weights & Biases). It sits above `methods/`: it calls them."""
