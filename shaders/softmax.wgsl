// softmax.wgsl — placeholder, being implemented.
