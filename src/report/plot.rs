//! A small log-log line plot rendered to RGB pixels, with a 5x7 bitmap font for labels, so the
//! report needs no font files and no plotting dependency.

/// One curve: a name and its (x, y) points, both > 0.
pub struct Series {
    pub name: String,
    pub points: Vec<(f64, f64)>,
}

const PALETTE: [[u8; 3]; 8] = [
    [31, 119, 180],
    [255, 127, 14],
    [44, 160, 44],
    [214, 39, 40],
    [148, 103, 189],
    [140, 86, 75],
    [227, 119, 194],
    [23, 190, 207],
];

/// Renders the series on log axes; returns `(width, height, rgb)`.
pub fn render(title: &str, x_label: &str, y_label: &str, series: &[Series]) -> (u32, u32, Vec<u8>) {
    let (w, h) = (900usize, 600usize);
    let mut img = vec![255u8; w * h * 3];
    let (left, right, top, bottom) = (80usize, 200usize, 40usize, 60usize);
    let pts = series.iter().flat_map(|s| s.points.iter()).filter(|(x, y)| *x > 0.0 && *y > 0.0);
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for &(x, y) in pts {
        x0 = x0.min(x.log10());
        x1 = x1.max(x.log10());
        y0 = y0.min(y.log10());
        y1 = y1.max(y.log10());
    }
    if x0 > x1 {
        (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
    }
    let (x0, x1, y0, y1) = (x0.floor(), x1.ceil().max(x0.floor() + 1.0), y0.floor(), y1.ceil().max(y0.floor() + 1.0));
    let (pw, ph) = ((w - left - right) as f64, (h - top - bottom) as f64);
    let map = |x: f64, y: f64| -> (f64, f64) {
        (left as f64 + (x.log10() - x0) / (x1 - x0) * pw, top as f64 + (1.0 - (y.log10() - y0) / (y1 - y0)) * ph)
    };
    let grey = [200, 200, 200];
    for d in x0 as i32..=x1 as i32 {
        let (px, _) = map(10f64.powi(d), 10f64.powi(y0 as i32));
        line(&mut img, w, (px, top as f64), (px, (h - bottom) as f64), grey);
        text(&mut img, w, px as usize - 10, h - bottom + 8, &format!("1e{d}"), [0, 0, 0]);
    }
    for d in y0 as i32..=y1 as i32 {
        let (_, py) = map(10f64.powi(x0 as i32), 10f64.powi(d));
        line(&mut img, w, (left as f64, py), ((w - right) as f64, py), grey);
        text(&mut img, w, 8, py as usize - 3, &format!("1e{d}"), [0, 0, 0]);
    }
    let black = [0, 0, 0];
    line(&mut img, w, (left as f64, top as f64), (left as f64, (h - bottom) as f64), black);
    line(&mut img, w, (left as f64, (h - bottom) as f64), ((w - right) as f64, (h - bottom) as f64), black);
    text(&mut img, w, left, 14, title, black);
    text(&mut img, w, left + (w - left - right) / 2 - 40, h - 24, x_label, black);
    text(&mut img, w, 8, 24, y_label, black);
    for (k, s) in series.iter().enumerate() {
        let c = PALETTE[k % PALETTE.len()];
        let p: Vec<(f64, f64)> =
            s.points.iter().filter(|(x, y)| *x > 0.0 && *y > 0.0).map(|&(x, y)| map(x, y)).collect();
        for pair in p.windows(2) {
            line(&mut img, w, pair[0], pair[1], c);
        }
        for &(px, py) in &p {
            for dy in -3i32..=3 {
                for dx in -3i32..=3 {
                    put(&mut img, w, px as i32 + dx, py as i32 + dy, c);
                }
            }
        }
        let ly = top + 10 + 16 * k;
        for dx in 0..20 {
            for dy in 0..3 {
                put(&mut img, w, (w - right + 15 + dx) as i32, (ly + 2 + dy) as i32, c);
            }
        }
        text(&mut img, w, w - right + 40, ly, &s.name, black);
    }
    (w as u32, h as u32, img)
}

fn put(img: &mut [u8], w: usize, x: i32, y: i32, c: [u8; 3]) {
    let h = img.len() / (3 * w);
    if x >= 0 && y >= 0 && (x as usize) < w && (y as usize) < h {
        let i = 3 * (y as usize * w + x as usize);
        img[i..i + 3].copy_from_slice(&c);
    }
}

fn line(img: &mut [u8], w: usize, a: (f64, f64), b: (f64, f64), c: [u8; 3]) {
    let n = ((b.0 - a.0).abs().max((b.1 - a.1).abs()) as usize).max(1);
    for i in 0..=n {
        let t = i as f64 / n as f64;
        put(img, w, (a.0 + t * (b.0 - a.0)).round() as i32, (a.1 + t * (b.1 - a.1)).round() as i32, c);
    }
}

/// Draws `s` with the 5x7 font at (x, y), upper-left corner; unknown characters are blank.
fn text(img: &mut [u8], w: usize, x: usize, y: usize, s: &str, c: [u8; 3]) {
    for (k, ch) in s.chars().enumerate() {
        let rows = glyph(ch.to_ascii_lowercase());
        for (r, bits) in rows.iter().enumerate() {
            for col in 0..5 {
                if bits >> (4 - col) & 1 == 1 {
                    put(img, w, (x + 6 * k + col) as i32, (y + r) as i32, c);
                }
            }
        }
    }
}

/// Rows of a 5x7 glyph, most significant of 5 bits on the left.
fn glyph(c: char) -> [u8; 7] {
    match c {
        '0' => [14, 17, 19, 21, 25, 17, 14],
        '1' => [4, 12, 4, 4, 4, 4, 14],
        '2' => [14, 17, 1, 2, 4, 8, 31],
        '3' => [31, 2, 4, 2, 1, 17, 14],
        '4' => [2, 6, 10, 18, 31, 2, 2],
        '5' => [31, 16, 30, 1, 1, 17, 14],
        '6' => [6, 8, 16, 30, 17, 17, 14],
        '7' => [31, 1, 2, 4, 8, 8, 8],
        '8' => [14, 17, 17, 14, 17, 17, 14],
        '9' => [14, 17, 17, 15, 1, 2, 12],
        'a' => [0, 0, 14, 1, 15, 17, 15],
        'b' => [16, 16, 22, 25, 17, 17, 30],
        'c' => [0, 0, 14, 16, 16, 17, 14],
        'd' => [1, 1, 13, 19, 17, 17, 15],
        'e' => [0, 0, 14, 17, 31, 16, 14],
        'f' => [6, 9, 8, 28, 8, 8, 8],
        'g' => [0, 15, 17, 17, 15, 1, 14],
        'h' => [16, 16, 22, 25, 17, 17, 17],
        'i' => [4, 0, 12, 4, 4, 4, 14],
        'j' => [2, 0, 6, 2, 2, 18, 12],
        'k' => [16, 16, 18, 20, 24, 20, 18],
        'l' => [12, 4, 4, 4, 4, 4, 14],
        'm' => [0, 0, 26, 21, 21, 17, 17],
        'n' => [0, 0, 22, 25, 17, 17, 17],
        'o' => [0, 0, 14, 17, 17, 17, 14],
        'p' => [0, 0, 30, 17, 30, 16, 16],
        'q' => [0, 0, 13, 19, 15, 1, 1],
        'r' => [0, 0, 22, 25, 16, 16, 16],
        's' => [0, 0, 14, 16, 14, 1, 30],
        't' => [8, 8, 28, 8, 8, 9, 6],
        'u' => [0, 0, 17, 17, 17, 19, 13],
        'v' => [0, 0, 17, 17, 17, 10, 4],
        'w' => [0, 0, 17, 17, 21, 21, 10],
        'x' => [0, 0, 17, 10, 4, 10, 17],
        'y' => [0, 0, 17, 17, 15, 1, 14],
        'z' => [0, 0, 31, 2, 4, 8, 31],
        '.' => [0, 0, 0, 0, 0, 12, 12],
        '-' => [0, 0, 0, 31, 0, 0, 0],
        '+' => [0, 4, 4, 31, 4, 4, 0],
        '(' => [2, 4, 8, 8, 8, 4, 2],
        ')' => [8, 4, 2, 2, 2, 4, 8],
        '/' => [0, 1, 2, 4, 8, 16, 0],
        ':' => [0, 12, 12, 0, 12, 12, 0],
        '_' => [0, 0, 0, 0, 0, 0, 31],
        ',' => [0, 0, 0, 0, 12, 4, 8],
        _ => [0; 7],
    }
}
