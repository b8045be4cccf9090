// conv2d.wgsl — placeholder, being implemented.
