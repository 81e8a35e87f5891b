"""The lap-to-lap transition learnt from solves: dataset, training, numpy inference, checks."""
