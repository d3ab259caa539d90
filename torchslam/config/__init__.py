"""Structured-config schemas (dataclasses registered in Hydra's ConfigStore) for the scripts in ``train/``."""
