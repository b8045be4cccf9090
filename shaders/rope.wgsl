// rope.wgsl — placeholder, being implemented.
