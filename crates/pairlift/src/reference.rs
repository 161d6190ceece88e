//! The salsa reference configuration of the benchmarks (docs/performance.md): the clip
//! knowledge base of `pairlift prepare salsa` (6,000 annotations by default) and the seed of the
//! README's sample command (takes 60_01 / 61_01, frame 1200). Public for `pairlift bench` and the
//! benchmarks; not a part of the method.

use anyhow::{Context, Result, bail};
use pairlift_core::knowledge::{KnowledgeBase, Sequence};
use pairlift_core::skeleton::{NJ, PosePair};
use pairlift_core::synth::{Pixels, realistic_view, render_clip};
use pairlift_io::salsa::{TAKES, Take, load_takes};
use rand::{RngExt, SeedableRng};
use serde_json::{Value, json};
use std::path::{Path, PathBuf};

/// How the knowledge-base clips are cut (the defaults of `pairlift prepare salsa`).
#[derive(Clone, Debug)]
pub struct ClipSettings {
    /// Clips.
    pub clips: usize,
    /// Frames a clip.
    pub clip_len: usize,
    /// Mocap frames between video frames.
    pub stride: usize,
    /// Close interaction: pelvises closer than this, metres.
    pub max_pelvis: f64,
    /// Random seed for clip starts and views.
    pub seed: u64,
}

impl Default for ClipSettings {
    fn default() -> Self {
        ClipSettings {
            clips: 300,
            clip_len: 20,
            stride: 4,
            max_pelvis: 1.0,
            seed: 1,
        }
    }
}

/// Whether the pair's pelvises are closer than `max` metres.
pub fn close(p: &PosePair, max: f64) -> bool {
    (p.0[0] - p.0[NJ]).length() < max
}

/// The knowledge-base clips: every clip's frames close, each clip under one world-fixed random
/// camera. Returns the sequences, each clip's record for views.json, and the number of starts.
pub fn salsa_clips(
    takes: &[Take],
    kb_takes: &[String],
    s: &ClipSettings,
) -> Result<(Vec<Sequence>, Vec<Value>, usize)> {
    // Every knowledge-base take among those loaded, or an error naming the one that is not.
    let chosen: Vec<&Take> = kb_takes
        .iter()
        .map(|n| {
            takes.iter().find(|t| &t.name == n).ok_or_else(|| {
                let have: Vec<&str> = takes.iter().map(|t| t.name.as_str()).collect();
                anyhow::anyhow!("take {n} was not loaded (loaded: {})", have.join(","))
            })
        })
        .collect::<Result<_>>()?;
    let span = (s.clip_len - 1) * s.stride;
    let starts: Vec<(usize, usize)> = chosen
        .iter()
        .enumerate()
        .flat_map(|(ti, t)| {
            let pairs = &t.pairs;
            let ok = move |st: usize| {
                (0..s.clip_len).all(|k| close(&pairs[st + k * s.stride], s.max_pelvis))
            };
            (0..pairs.len().saturating_sub(span))
                .filter(move |&st| ok(st))
                .map(move |st| (ti, st))
        })
        .collect();
    if starts.is_empty() {
        bail!(
            "no clip of {} close frames in takes {}",
            s.clip_len,
            kb_takes.join(",")
        );
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(s.seed);
    let mut seqs = Vec::with_capacity(s.clips);
    let mut views = Vec::with_capacity(s.clips);
    for c in 0..s.clips {
        let (ti, st) = starts[rng.random_range(0..starts.len())];
        let t = &kb_takes[ti];
        let pairs: Vec<PosePair> = (0..s.clip_len)
            .map(|k| chosen[ti].pairs[st + k * s.stride])
            .collect();
        let view = realistic_view(&mut rng);
        let clip = render_clip(&pairs, view, Pixels::default(), 0)
            .with_context(|| format!("take {t}, frame {st}: degenerate pose-pair"))?;
        let name = format!("take{t}-clip{c:03}");
        views.push(json!({
            "sequence": name, "take": t, "first_mocap_frame": st, "stride": s.stride,
            "camera_view": {"psi": view.psi, "phi": view.phi},
            "views": clip.views.iter().map(|v| json!({"psi": v.psi, "phi": v.phi})).collect::<Vec<_>>(),
        }));
        seqs.push(Sequence {
            name,
            frames: clip.frames,
        });
    }
    Ok((seqs, views, starts.len()))
}

/// The `cmu-salsa` folder of [`pairlift_io::data::data_dir`], where it holds the takes.
pub fn salsa_dir() -> Option<PathBuf> {
    let d = pairlift_io::data::data_dir().join("cmu-salsa");
    d.join("60").is_dir().then_some(d)
}

/// The reference data: a knowledge base and the seed pose-pair.
pub struct Fixture {
    /// The knowledge base of the salsa clips.
    pub kb: KnowledgeBase,
    /// The seed pose-pair: take 01, frame 1200, metres.
    pub seed: PosePair,
}

/// The salsa takes every reference knowledge base is cut from.
pub fn all_takes(data: &Path) -> Result<Vec<Take>> {
    let names: Vec<String> = TAKES.iter().map(|s| s.to_string()).collect();
    Ok(load_takes(data, &names)?)
}

/// The reference knowledge base of `clips` clips of 20 frames (300 = the 6,000 annotations of
/// `pairlift prepare salsa`; more clips are cut the same way, synthetic but realistic) and the
/// seed of take 01, frame 1200.
pub fn fixture(takes: &[Take], clips: usize) -> Result<Fixture> {
    fixture_at(takes, clips, ClipSettings::default().stride)
}

/// [`fixture`] with its clips' frames `stride` mocap frames apart (4: 30 fps video; 1: the
/// mocap's own 120 fps, a denser knowledge base).
pub fn fixture_at(takes: &[Take], clips: usize, stride: usize) -> Result<Fixture> {
    let names: Vec<String> = takes.iter().map(|t| t.name.clone()).collect();
    let s = ClipSettings {
        clips,
        stride,
        ..ClipSettings::default()
    };
    let (seqs, _, _) = salsa_clips(takes, &names, &s)?;
    let kb = KnowledgeBase::new(&seqs)?;
    let seed = *takes
        .iter()
        .find(|t| t.name == "01")
        .and_then(|t| t.pairs.get(1200))
        .context("take 01 has no frame 1200")?;
    Ok(Fixture { kb, seed })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_take_that_was_not_loaded_is_an_error_not_a_panic() {
        let Err(e) = salsa_clips(&[], &["01".to_string()], &ClipSettings::default()) else {
            panic!("a take that was not loaded is refused");
        };
        assert_eq!(e.to_string(), "take 01 was not loaded (loaded: )");
    }
}
