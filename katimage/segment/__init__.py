"""The segmentation chain: stage protocol, pipelines, measurement, trust rules."""
