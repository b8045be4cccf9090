// conv_transpose2d.wgsl — placeholder, being implemented.
