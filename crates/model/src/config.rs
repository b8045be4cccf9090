//! The DUSt3R-family model configuration: the constructor keyword arguments of the official
//! `AsymmetricCroCo3DStereo` as the published `config.json` files hold them (docs/model.md §1), with
//! named presets for the released variants and arbitrary dimensions for tests.
//!
//! The published files contain the non-standard JSON tokens `Infinity` / `-Infinity`
//! (`depth_mode = ["exp", -Infinity, Infinity]`); [`parse_json_relaxed`] accepts them.

use serde_json::Value;

use crate::error::{Error, Result};

/// Which head turns decoder tokens into the 4-channel map (x, y, z, conf).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum HeadType {
    /// `LinearPts3d`: one Linear to `4·p²` per token, then pixel shuffle (docs/model.md §7.1).
    Linear,
    /// `DPTOutputAdapter_fix` with hooks `[0, 2L/4, 3L/4, L]` (docs/model.md §7.2).
    Dpt,
}

impl HeadType {
    /// The `head_type` string of `config.json`.
    pub fn name(self) -> &'static str {
        match self {
            HeadType::Linear => "linear",
            HeadType::Dpt => "dpt",
        }
    }
}

/// How the human (SMPL) prior is fused (docs/model.md §12.4).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Fusion {
    /// Mono point map only (`pm_mono`); Align3R exactly when `pm_depth = 0`.
    None,
    /// A second point-map chain for SMPL whose injections are added ("w/o FFM").
    Add,
    /// The Feature Fusion Module (HuPrior3R).
    Ffm,
}

impl Fusion {
    /// The `fusion` string of `config.json`.
    pub fn name(self) -> &'static str {
        match self {
            Fusion::None => "none",
            Fusion::Add => "add",
            Fusion::Ffm => "ffm",
        }
    }
    /// Reads a `fusion` string (`none`, `add`, `ffm`).
    pub fn parse(s: &str) -> Option<Fusion> {
        match s {
            "none" => Some(Fusion::None),
            "add" => Some(Fusion::Add),
            "ffm" => Some(Fusion::Ffm),
            _ => None,
        }
    }
}

/// The configuration of the prior branch of Align3R / HuPrior3R: the network's layers that read
/// the per-view prior maps (docs/model.md §10, docs/model.md §12).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PriorConfig {
    /// How the SMPL point tokens are fused with the mono ones.
    pub fusion: Fusion,
    /// Blocks of the point-map encoders `pm_mono` / `pm_smpl` (0 = Align3R's bare patch embed).
    pub pm_depth: usize,
}

/// Heads of the FFM cross-attention (docs/model.md §12.2).
pub const FFM_HEADS: usize = 8;

/// A DUSt3R-family architecture: the `AsymmetricCroCo3DStereo` constructor arguments, plus the
/// prior branch and refinement network a checkpoint holds.
#[derive(Clone, Debug, PartialEq)]
pub struct Config {
    /// Encoder width `Ce`.
    pub enc_embed_dim: usize,
    /// Encoder blocks.
    pub enc_depth: usize,
    /// Encoder attention heads.
    pub enc_num_heads: usize,
    /// Decoder width `Cd`.
    pub dec_embed_dim: usize,
    /// Decoder blocks per view `L`.
    pub dec_depth: usize,
    /// Decoder attention heads.
    pub dec_num_heads: usize,
    /// MLP hidden width over block width.
    pub mlp_ratio: usize,
    /// Patch size `p` (16 for every released model).
    pub patch_size: usize,
    /// The downstream head.
    pub head_type: HeadType,
    /// `img_size` of the constructor: (H, W). Sets the default preprocessing size (`img_size.0`);
    /// no weight depends on it.
    pub img_size: (usize, usize),
    /// RoPE2D base, from `pos_embed = "RoPE{base}"`.
    pub rope_base: f32,
    /// The prior branch (the layers reading the network priors); `None` = plain DUSt3R. From a checkpoint it is detected
    /// from the tensors (docs/model.md §14.2); `config.json` may state `fusion` / `pm_depth`, which
    /// must then agree.
    pub prior: Option<PriorConfig>,
    /// The human-centric refinement network (`ref.*`, docs/model.md §13) is present. Detected from a
    /// checkpoint's tensors.
    pub refine: bool,
}

/// The presets, by name.
pub const PRESETS: [&str; 4] = [
    "dust3r_224_linear",
    "dust3r_512_linear",
    "dust3r_512_dpt",
    "monst3r_512_dpt",
];

impl Config {
    /// A released architecture by name (see [`PRESETS`]). MonST3R (and Align3R's trunk) is the
    /// DUSt3R-512-DPT architecture.
    pub fn preset(name: &str) -> Result<Config> {
        let vit_l_b = |head_type, img| Config {
            enc_embed_dim: 1024,
            enc_depth: 24,
            enc_num_heads: 16,
            dec_embed_dim: 768,
            dec_depth: 12,
            dec_num_heads: 12,
            mlp_ratio: 4,
            patch_size: 16,
            head_type,
            img_size: (img, img),
            rope_base: 100.0,
            prior: None,
            refine: false,
        };
        match name {
            "dust3r_224_linear" => Ok(vit_l_b(HeadType::Linear, 224)),
            "dust3r_512_linear" => Ok(vit_l_b(HeadType::Linear, 512)),
            "dust3r_512_dpt" | "monst3r_512_dpt" => Ok(vit_l_b(HeadType::Dpt, 512)),
            "align3r_512_dpt" => Ok(Config {
                prior: Some(PriorConfig {
                    fusion: Fusion::None,
                    pm_depth: 0,
                }),
                ..vit_l_b(HeadType::Dpt, 512)
            }),
            "huprior3r_512_dpt" => Ok(Config {
                prior: Some(PriorConfig {
                    fusion: Fusion::Ffm,
                    pm_depth: 2,
                }),
                refine: true,
                ..vit_l_b(HeadType::Dpt, 512)
            }),
            other => Err(Error::config(
                "preset",
                format!("unknown model preset `{other}` (known: {})", PRESETS.join(", ")),
            )),
        }
    }

    /// Reads the constructor arguments from `config.json` text (`what` names the source in errors).
    pub fn from_json(text: &str, what: &str) -> Result<Config> {
        let v = parse_json_relaxed(text).map_err(|e| Error::config(what, format!("not valid JSON: {e}")))?;
        Config::from_value(&v, what)
    }

    /// Reads the constructor arguments from parsed JSON (`what` names the source in errors).
    pub fn from_value(v: &Value, what: &str) -> Result<Config> {
        let bad = |key: &str, msg: String| Error::config(what, format!("`{key}` {msg}"));
        let obj = v
            .as_object()
            .ok_or_else(|| Error::config(what, "expected a JSON object of constructor arguments"))?;
        let uint = |key: &str, default: Option<usize>| -> Result<usize> {
            match obj.get(key) {
                None => default.ok_or_else(|| bad(key, "is missing".into())),
                Some(x) => match x.as_u64() {
                    Some(n) if n > 0 => Ok(n as usize),
                    _ => Err(bad(key, format!("must be a positive integer, got {x}"))),
                },
            }
        };
        let text = |key: &str, default: &str| -> Result<String> {
            match obj.get(key) {
                None => Ok(default.to_string()),
                Some(Value::String(s)) => Ok(s.clone()),
                Some(x) => Err(bad(key, format!("must be a string, got {x}"))),
            }
        };
        let head_type = match text("head_type", "linear")?.as_str() {
            "linear" => HeadType::Linear,
            "dpt" => HeadType::Dpt,
            other => return Err(bad("head_type", format!("`{other}` is not supported (linear or dpt)"))),
        };
        let output_mode = text("output_mode", "pts3d")?;
        if output_mode != "pts3d" {
            return Err(bad("output_mode", format!("`{output_mode}` is not supported (pts3d)")));
        }
        let pos_embed = text("pos_embed", "RoPE100")?;
        let rope_base = pos_embed
            .strip_prefix("RoPE")
            .and_then(|b| b.parse::<f32>().ok())
            .filter(|b| *b > 1.0)
            .ok_or_else(|| {
                bad(
                    "pos_embed",
                    format!("`{pos_embed}` is not supported (RoPE<base>, e.g. RoPE100)"),
                )
            })?;
        check_mode(obj.get("depth_mode"), "depth_mode", f64::NEG_INFINITY, what)?;
        check_mode(obj.get("conf_mode"), "conf_mode", 1.0, what)?;
        let img_size = match obj.get("img_size") {
            None => (512, 512),
            Some(Value::Array(a)) if a.len() == 2 && a.iter().all(|x| x.as_u64().is_some_and(|n| n > 0)) => {
                (a[0].as_u64().unwrap() as usize, a[1].as_u64().unwrap() as usize)
            }
            Some(x) if x.as_u64().is_some_and(|n| n > 0) => {
                let n = x.as_u64().unwrap() as usize;
                (n, n)
            }
            Some(x) => return Err(bad("img_size", format!("must be [H, W] or an integer, got {x}"))),
        };
        let fusion = match obj.get("fusion") {
            None => None,
            Some(Value::String(f)) => {
                Some(Fusion::parse(f).ok_or_else(|| bad("fusion", format!("`{f}` is not one of none, add, ffm")))?)
            }
            Some(x) => return Err(bad("fusion", format!("must be a string, got {x}"))),
        };
        let pm_depth = match obj.get("pm_depth") {
            None => None,
            Some(x) => Some(
                x.as_u64()
                    .ok_or_else(|| bad("pm_depth", format!("must be a non-negative integer, got {x}")))?
                    as usize,
            ),
        };
        let prior = match (fusion, pm_depth) {
            (None, None) => None,
            (f, d) => Some(PriorConfig {
                fusion: f.unwrap_or(Fusion::Ffm),
                pm_depth: d.unwrap_or(0),
            }),
        };
        let cfg = Config {
            enc_embed_dim: uint("enc_embed_dim", Some(1024))?,
            enc_depth: uint("enc_depth", Some(24))?,
            enc_num_heads: uint("enc_num_heads", Some(16))?,
            dec_embed_dim: uint("dec_embed_dim", Some(768))?,
            dec_depth: uint("dec_depth", Some(12))?,
            dec_num_heads: uint("dec_num_heads", Some(12))?,
            mlp_ratio: uint("mlp_ratio", Some(4))?,
            patch_size: uint("patch_size", Some(16))?,
            head_type,
            img_size,
            rope_base,
            prior,
            refine: false,
        };
        cfg.validate(what)?;
        Ok(cfg)
    }

    /// Checks the dimensions the kernels need (head dims divisible by 4 for RoPE2D, …).
    pub fn validate(&self, what: &str) -> Result<()> {
        for (key, dim, heads) in [
            ("enc", self.enc_embed_dim, self.enc_num_heads),
            ("dec", self.dec_embed_dim, self.dec_num_heads),
        ] {
            if dim % heads != 0 || (dim / heads) % 4 != 0 {
                return Err(Error::config(what, format!(
                    "{key}_embed_dim {dim} with {key}_num_heads {heads} gives a head dim that is not a multiple of 4 (RoPE2D needs one)"
                )));
            }
        }
        if let Some(p) = self.prior {
            if self.n_pc() == 0 {
                return Err(Error::config(
                    what,
                    format!(
                        "a depth-prior branch needs dec_depth ≥ 6 (dec_blocks_pc has dec_depth/2 − 2 blocks), got {}",
                        self.dec_depth
                    ),
                ));
            }
            if p.fusion == Fusion::Ffm && !self.dec_embed_dim.is_multiple_of(4 * FFM_HEADS) {
                return Err(Error::config(
                    what,
                    format!(
                        "the FFM's {FFM_HEADS}-head attention needs dec_embed_dim divisible by {}, got {}",
                        4 * FFM_HEADS,
                        self.dec_embed_dim
                    ),
                ));
            }
        }
        if self.refine && self.prior.map(|p| p.fusion) != Some(Fusion::Ffm) {
            return Err(Error::config(
                what,
                "the refinement network (ref.*) exists only for fusion = ffm",
            ));
        }
        if self.head_type == HeadType::Dpt && self.patch_size != 16 {
            return Err(Error::config(
                what,
                format!("the DPT head is built for patch_size 16, got {}", self.patch_size),
            ));
        }
        Ok(())
    }

    /// Blocks of the point-map branch `dec_blocks_pc`: `dec_depth/2 − 2` (docs/model.md §10.2).
    pub fn n_pc(&self) -> usize {
        (self.dec_depth / 2).saturating_sub(2)
    }

    /// DPT hooks `[0, 2L/4, 3L/4, L]` into the 1 + L decoder entries (docs/model.md §7.2).
    pub fn dpt_hooks(&self) -> [usize; 4] {
        let l = self.dec_depth;
        [0, l * 2 / 4, l * 3 / 4, l]
    }

    /// The constructor arguments as published `config.json` text (with `Infinity` tokens).
    pub fn to_json(&self) -> String {
        format!(
            "{{\n  \"conf_mode\": [\"exp\", 1, Infinity],\n  \"dec_depth\": {},\n  \"dec_embed_dim\": {},\n  \"dec_num_heads\": {},\n  \"depth_mode\": [\"exp\", -Infinity, Infinity],\n  \"enc_depth\": {},\n  \"enc_embed_dim\": {},\n  \"enc_num_heads\": {},\n  \"head_type\": \"{}\",\n  \"img_size\": [{}, {}],\n  \"landscape_only\": false,\n  \"mlp_ratio\": {},\n  \"output_mode\": \"pts3d\",\n  \"patch_embed_cls\": \"PatchEmbedDust3R\",\n  \"patch_size\": {},\n  \"pos_embed\": \"RoPE{}\"{}\n}}\n",
            self.dec_depth,
            self.dec_embed_dim,
            self.dec_num_heads,
            self.enc_depth,
            self.enc_embed_dim,
            self.enc_num_heads,
            self.head_type.name(),
            self.img_size.0,
            self.img_size.1,
            self.mlp_ratio,
            self.patch_size,
            self.rope_base,
            self.prior.map_or(String::new(), |p| format!(
                ",\n  \"fusion\": \"{}\",\n  \"pm_depth\": {}",
                p.fusion.name(),
                p.pm_depth
            ))
        )
    }
}

/// `depth_mode` / `conf_mode` must be `["exp", lo, inf]` with the given lower bound: the only
/// post-processing the engine implements (and the only one any released model uses).
fn check_mode(v: Option<&Value>, key: &str, lo: f64, what: &str) -> Result<()> {
    let Some(v) = v else { return Ok(()) };
    let ok = v.as_array().is_some_and(|a| {
        a.len() == 3
            && a[0].as_str() == Some("exp")
            && relaxed_number(&a[1]) == Some(lo)
            && relaxed_number(&a[2]) == Some(f64::INFINITY)
    });
    if ok {
        Ok(())
    } else {
        Err(Error::config(
            what,
            format!(
                "`{key}` = {v} is not supported (expected [\"exp\", {}, Infinity])",
                if lo.is_infinite() {
                    "-Infinity".to_string()
                } else {
                    lo.to_string()
                }
            ),
        ))
    }
}

/// A JSON number, or one of the strings `parse_json_relaxed` turns `Infinity`, `-Infinity` and
/// `NaN` into.
pub fn relaxed_number(v: &Value) -> Option<f64> {
    match v {
        Value::Number(n) => n.as_f64(),
        Value::String(s) => match s.as_str() {
            "Infinity" => Some(f64::INFINITY),
            "-Infinity" => Some(f64::NEG_INFINITY),
            "NaN" => Some(f64::NAN),
            _ => None,
        },
        _ => None,
    }
}

/// Parses JSON that may contain Python's `json.dumps` tokens `Infinity`, `-Infinity` and `NaN`
/// outside strings; each becomes a JSON string of the same text (read back with
/// [`relaxed_number`]).
pub fn parse_json_relaxed(text: &str) -> serde_json::Result<Value> {
    let mut out = String::with_capacity(text.len() + 32);
    let mut chars = text.char_indices().peekable();
    let mut in_string = false;
    while let Some((i, c)) = chars.next() {
        if in_string {
            out.push(c);
            if c == '\\' {
                if let Some((_, e)) = chars.next() {
                    out.push(e);
                }
            } else if c == '"' {
                in_string = false;
            }
            continue;
        }
        if c == '"' {
            in_string = true;
            out.push(c);
            continue;
        }
        let rest = &text[i..];
        let token = ["-Infinity", "Infinity", "NaN"]
            .into_iter()
            .find(|t| rest.starts_with(t));
        if let Some(t) = token {
            out.push('"');
            out.push_str(t);
            out.push('"');
            for _ in 1..t.len() {
                chars.next();
            }
        } else {
            out.push(c);
        }
    }
    serde_json::from_str(&out)
}

#[cfg(test)]
mod tests {
    use super::*;

    const PUBLISHED_512_DPT: &str = r#"{"conf_mode": ["exp", 1, Infinity], "dec_depth": 12, "dec_embed_dim": 768,
        "dec_num_heads": 12, "depth_mode": ["exp", -Infinity, Infinity], "enc_depth": 24, "enc_embed_dim": 1024,
        "enc_num_heads": 16, "head_type": "dpt", "img_size": [512, 512], "landscape_only": false,
        "output_mode": "pts3d", "patch_embed_cls": "PatchEmbedDust3R", "pos_embed": "RoPE100"}"#;

    #[test]
    fn published_config_with_infinity_tokens_parses_to_the_preset() {
        let c = Config::from_json(PUBLISHED_512_DPT, "config.json").unwrap();
        assert_eq!(c, Config::preset("dust3r_512_dpt").unwrap());
        assert_eq!(c.dpt_hooks(), [0, 6, 9, 12]);
    }

    #[test]
    fn infinity_inside_strings_is_left_alone() {
        let v = parse_json_relaxed(r#"{"a": "Infinity and -Infinity \" NaN", "b": [-Infinity, NaN]}"#).unwrap();
        assert_eq!(v["a"], "Infinity and -Infinity \" NaN");
        assert_eq!(relaxed_number(&v["b"][0]), Some(f64::NEG_INFINITY));
        assert!(relaxed_number(&v["b"][1]).unwrap().is_nan());
    }

    #[test]
    fn to_json_round_trips() {
        for p in PRESETS {
            let c = Config::preset(p).unwrap();
            assert_eq!(Config::from_json(&c.to_json(), p).unwrap(), c);
        }
    }

    #[test]
    fn unsupported_settings_are_named() {
        let e = Config::from_json(&PUBLISHED_512_DPT.replace("\"dpt\"", "\"mlp\""), "x.json").unwrap_err();
        assert!(e.to_string().contains("head_type"), "{e}");
        let e = Config::from_json(
            &PUBLISHED_512_DPT.replace("[\"exp\", 1, Infinity]", "[\"linear\", 1, Infinity]"),
            "x.json",
        )
        .unwrap_err();
        assert!(e.to_string().contains("conf_mode"), "{e}");
        let e = Config::from_json(
            &PUBLISHED_512_DPT.replace("\"enc_num_heads\": 16", "\"enc_num_heads\": 7"),
            "x.json",
        )
        .unwrap_err();
        assert!(e.to_string().contains("enc_num_heads"), "{e}");
        assert!(Config::from_json("{", "x.json")
            .unwrap_err()
            .to_string()
            .contains("x.json"));
    }
}
