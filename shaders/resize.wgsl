// resize.wgsl — placeholder, being implemented.
