"""Entry-point logic: run(cfg) per entry point; the only code that reads DictConfig."""
