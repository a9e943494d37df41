"""The segmentation chain: stage protocol, pipelines, measurement, trust rules.

>>> from katimage.segment import default_pipeline
>>> default_pipeline()
Pipeline(flatfield -> gaussian -> valley -> watershed -> label -> measure)
"""

from katimage.segment.pipeline import Pipeline, SegmentationResult, default_pipeline, measure_micrograph
from katimage.segment.stages import (
    STAGE_KINDS,
    FilterStage,
    LabelStage,
    MeasureStage,
    SplitStage,
    Stage,
    ThresholdStage,
)

__all__ = [
    "FilterStage",
    "LabelStage",
    "MeasureStage",
    "Pipeline",
    "STAGE_KINDS",
    "SegmentationResult",
    "SplitStage",
    "Stage",
    "ThresholdStage",
    "default_pipeline",
    "measure_micrograph",
]
