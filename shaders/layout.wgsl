// layout.wgsl — placeholder, being implemented.
