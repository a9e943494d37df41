# npe2 manifest of the katimage napari plugin. Every python_name is imported lazily,
# only when napari uses the contribution: katimage's core never imports napari or Qt.
name: katimage
display_name: katimage - Kinetic Adhesion Test
contributions:
  commands:
    - id: katimage.get_reader
      title: Open a micrograph with its pixel size
      python_name: katimage.napari._reader:get_reader
    - id: katimage.segmentation_widget
      title: Segmentation (katimage pipeline)
      python_name: katimage.napari._segment_widget:SegmentationWidget
    - id: katimage.dc_widget
      title: PSD and critical diameter d_C
      python_name: katimage.napari._dc_widget:DcWidget
    - id: katimage.ricm_widget
      title: RICM contacts (a0, Gamma by Eq. 14)
      python_name: katimage.napari._ricm_widget:RicmWidget
    - id: katimage.sample_kat_field
      title: Synthetic KAT particle field
      python_name: katimage.napari._sample_data:kat_field
    - id: katimage.sample_ricm_contact
      title: Synthetic RICM contact
      python_name: katimage.napari._sample_data:ricm_contact
  readers:
    - command: katimage.get_reader
      filename_patterns: ["*.tif", "*.tiff", "*.TIF", "*.TIFF", "*.png", "*.PNG", "*.bmp", "*.BMP"]
      accepts_directories: false
  widgets:
    - command: katimage.segmentation_widget
      display_name: Segmentation
    - command: katimage.dc_widget
      display_name: PSD and d_C
    - command: katimage.ricm_widget
      display_name: RICM contacts
  sample_data:
    - command: katimage.sample_kat_field
      key: kat_field
      display_name: Synthetic KAT field
    - command: katimage.sample_ricm_contact
      key: ricm_contact
      display_name: Synthetic RICM contact
