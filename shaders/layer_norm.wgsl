// layer_norm.wgsl — placeholder, being implemented.
