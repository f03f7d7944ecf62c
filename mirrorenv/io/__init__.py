"""Layer 1, files: image formats with atomic output (``images``) and the cube map's
layouts on disk, crosses, strips and six files (``cubelayouts``)."""
