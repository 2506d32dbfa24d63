//! The gutter: rings of pixels around the charts that repeat their nearest cell, so that
//! bilinear filtering and mip-maps do not pull in black.

use rayon::prelude::*;

use super::EMPTY;

const NEIGHBOURS: [(i32, i32); 8] = [(-1, 0), (1, 0), (0, -1), (0, 1), (-1, -1), (1, -1), (-1, 1), (1, 1)];

/// Grows the owned region by `rings` 8-connected rings; returns the new pixels and their owners.
/// Each ring fills the empty pixels next to the region as it stood before the ring, each from
/// its first owned neighbour in a fixed order: nearest-first and independent of visiting order.
/// Only the neighbours of the previous ring are examined.
pub(super) fn dilate(owner: &mut [u32], w: usize, h: usize, rings: u32) -> Vec<(u32, u32)> {
    let mut frontier: Vec<u32> = Vec::new();
    let mut gutter = Vec::new();
    let at = |pix: u32, (dx, dy): (i32, i32)| -> Option<usize> {
        let (x, y) = ((pix as usize % w) as i32 + dx, (pix as usize / w) as i32 + dy);
        (x >= 0 && y >= 0 && x < w as i32 && y < h as i32).then(|| y as usize * w + x as usize)
    };
    for ring_index in 0..rings {
        let candidates: Vec<u32> = if ring_index == 0 {
            // The first ring borders every chart: scan the rows in parallel, in pixel order. An
            // empty pixel is next to the region when the owned pixels of its three rows, widened
            // by a column each way, reach it: whole-row passes over 64 pixels a word.
            let words = w.div_ceil(64);
            let owned: Vec<u64> = owner
                .par_chunks(w)
                .flat_map_iter(|row| {
                    row.chunks(64).map(|c| c.iter().rev().fold(0u64, |b, &o| (b << 1) | u64::from(o != EMPTY)))
                })
                .collect();
            let last = if w.is_multiple_of(64) { u64::MAX } else { (1u64 << (w % 64)) - 1 };
            (0..h)
                .into_par_iter()
                .flat_map_iter(|y| {
                    let row = |r: usize| &owned[r * words..(r + 1) * words];
                    let near: Vec<u64> = (0..words)
                        .map(|k| {
                            [y.checked_sub(1), Some(y), (y + 1 < h).then_some(y + 1)]
                                .into_iter()
                                .flatten()
                                .fold(0, |b, r| b | row(r)[k])
                        })
                        .collect();
                    let mut hits = Vec::new();
                    for k in 0..words {
                        let from_left = (near[k] << 1) | if k > 0 { near[k - 1] >> 63 } else { 0 };
                        let from_right = (near[k] >> 1) | if k + 1 < words { near[k + 1] << 63 } else { 0 };
                        let mut bits = (near[k] | from_left | from_right) & !row(y)[k];
                        if k + 1 == words {
                            bits &= last;
                        }
                        while bits != 0 {
                            hits.push((y * w + k * 64 + bits.trailing_zeros() as usize) as u32);
                            bits &= bits - 1;
                        }
                    }
                    hits.into_iter()
                })
                .collect()
        } else {
            let mut c: Vec<u32> = frontier
                .iter()
                .flat_map(|&p| NEIGHBOURS.iter().filter_map(move |&d| at(p, d)))
                .filter(|&q| owner[q] == EMPTY)
                .map(|q| q as u32)
                .collect();
            c.sort_unstable();
            c.dedup();
            c
        };
        let ring: Vec<(u32, u32)> = candidates
            .par_iter()
            .map(|&pix| {
                let o = NEIGHBOURS.iter().find_map(|&d| at(pix, d).map(|q| owner[q]).filter(|&o| o != EMPTY));
                (pix, o.expect("a candidate has an owned neighbour"))
            })
            .collect();
        if ring.is_empty() {
            break;
        }
        for &(pix, o) in &ring {
            owner[pix as usize] = o;
        }
        frontier = candidates;
        gutter.extend(ring);
    }
    gutter.sort_unstable();
    gutter
}
