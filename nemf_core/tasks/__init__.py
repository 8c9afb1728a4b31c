"""The NeMF capabilities as library calls: each takes motions and options, returns motions."""
