// attention.wgsl — placeholder, being implemented.
