"""Entry-point logic: run(cfg) for datagen / train / evaluate / predict; the only place that reads DictConfig."""
