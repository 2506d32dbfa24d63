//! Shards: the part of a bake that `--shard I/N` takes, and merging the parts into the
//! outputs of the whole bake.

use std::ops::Range;
use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::output::{self, Channel, ShardRecord};
use crate::samples::Samples;
use crate::scene::BakeJob;
use crate::scene::Options;

use super::Clock;
use super::finish::finish;
use super::layout::{Source, plan};
use super::pass::pass;
use super::prepare::prepare;
use super::summary::{BakeError, Summary};
use crate::bake::LayerStats;

/// Which layers, and which atlas rows, a shard bakes: layers round-robin when there are at
/// least as many layers as shards, else bands of rows of every layer.
pub(super) fn shard_part(job: &BakeJob) -> (Vec<usize>, Option<Range<u32>>) {
    let all: Vec<usize> = (0..job.layers.len()).collect();
    match job.shard {
        None => (all, None),
        Some(s) if job.layers.len() >= s.count as usize => {
            (all.into_iter().filter(|i| i % s.count as usize == s.index as usize).collect(), None)
        }
        Some(s) => {
            let h = job.resolution as u64;
            let rows = (s.index as u64 * h / s.count as u64) as u32..((s.index as u64 + 1) * h / s.count as u64) as u32;
            (all, Some(rows))
        }
    }
}

/// Joins shard files into the outputs of the whole bake, byte-identical to baking on one
/// machine. The scene is read from the shards' metadata; `out` names the result.
pub fn merge(out: &Path, shards: &[PathBuf]) -> Result<Summary, BakeError> {
    let merge_err = |path: &Path, reason: String| BakeError::Merge { path: path.to_path_buf(), reason };
    let mut parts = Vec::new();
    for path in shards {
        let image = output::read_exr(path).map_err(|r| merge_err(path, r))?;
        let meta: ShardRecord = image
            .metadata
            .as_deref()
            .and_then(|m| serde_json::from_str(m).ok())
            .ok_or_else(|| merge_err(path, "not a shard (bake it with --shard I/N)".into()))?;
        parts.push((path.clone(), image, meta));
    }
    let Some((first_path, _, first)) = parts.first() else {
        return Err(merge_err(out, "no shard files given".into()));
    };
    let (scene, count) = (&first.scene, first.shard.count);
    let mut seen = vec![false; count as usize];
    for (path, _, meta) in &parts {
        if &meta.scene != scene {
            return Err(merge_err(path, format!("baked from another scene than {}", first_path.display())));
        }
        let i = meta.shard.index as usize;
        if meta.shard.count != count || i >= seen.len() || std::mem::replace(&mut seen[i], true) {
            return Err(merge_err(path, "shard index repeated or out of range".into()));
        }
    }
    if let Some(missing) = seen.iter().position(|s| !s) {
        return Err(merge_err(out, format!("shard {missing}/{count} is missing; give every shard")));
    }
    let mut options = Options::from_table(&first_path.display().to_string(), scene)?;
    options.out = Some(out.to_path_buf());
    let job = options.build()?;

    let mut summary = Summary::default();
    let mut clock = Clock(Instant::now());
    let prepared = prepare(&job, &mut summary, &mut clock)?;
    let names = job.channels.layer_names();
    let size = (job.resolution as usize).pow(2);
    let mut planes: Vec<Vec<Channel>> = job
        .layers
        .iter()
        .map(|_| {
            names.iter().map(|n| Channel { name: n.to_string(), values: Samples::zeros(size, job.half) }).collect()
        })
        .collect();
    let mut stats = vec![LayerStats::default(); job.layers.len()];
    for (path, image, meta) in &parts {
        let ids = &meta.shard.layers;
        let rows = meta.shard.rows.map(|[a, b]| (a as usize, b as usize));
        let w = job.resolution as usize;
        let (lo, hi) = rows.map_or((0, size), |(a, b)| (a * w, b * w));
        if lo > hi || hi > size {
            return Err(merge_err(path, "rows out of the atlas".into()));
        }
        for (k, &i) in ids.iter().enumerate() {
            let layer = job.layers.get(i).ok_or_else(|| merge_err(path, format!("layer {i} is not in the scene")))?;
            for plane in &mut planes[i] {
                let src = image
                    .samples(&format!("{}.{}", layer.name, plane.name))
                    .ok_or_else(|| merge_err(path, format!("channel {}.{} missing", layer.name, plane.name)))?;
                if src.len() != size {
                    return Err(merge_err(path, "atlas size differs from the scene's".into()));
                }
                plane.values.copy_from(lo, src, lo, hi - lo).map_err(|e| merge_err(path, e))?;
            }
            let part = meta.layer_stats.get(k).copied().unwrap_or_default();
            stats[i].add(&LayerStats::from_tuple(part, meta.layer_underflow.get(k).copied().unwrap_or((0, 0.0))));
        }
    }
    let layer_ids: Vec<usize> = (0..job.layers.len()).collect();
    let files = plan(&job, &layer_ids)?;
    let outcome = pass(
        &job,
        &prepared,
        &layer_ids,
        None,
        &Source::Shards(&planes),
        files,
        &mut summary,
        &mut clock,
        &mut |_| {},
    )?;
    summary.layers = stats;
    finish(&job, &prepared, &layer_ids, None, outcome, &mut summary)?;
    clock.lap(&mut summary, "write");
    Ok(summary)
}
