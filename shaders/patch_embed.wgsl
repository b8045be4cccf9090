// patch_embed.wgsl — placeholder, being implemented.
