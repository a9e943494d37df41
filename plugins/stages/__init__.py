"""Built-in image stages of the segmentation chain (kind ``stage``)."""
