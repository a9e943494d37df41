"""napari plugin (npe2): reader, widgets and sample data. Imported only by napari."""
