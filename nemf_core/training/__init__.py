"""Training the NeMF prior and the global motion predictor on a dataset built by ``nemf data build``."""
