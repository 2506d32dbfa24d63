//! The viewer in a real browser: bake the sphere, write the three.js viewer, open it in headless
//! Chromium (software WebGL) through a local server, take a screenshot, and check that sparkle
//! pixels are present, clustered around the highlight the map predicts, and absent when the map
//! is zeroed (the test for the test), with the three.js built into the binary. Needs `chromium`
//! (Debian), so it is `#[ignore]`d: `.ci/run` installs it and runs it with `--include-ignored`,
//! where a missing client fails it.

use std::io::{BufRead, BufReader, Write};
use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::Command;

use glam::DVec3;

#[path = "common/cli.rs"]
mod cli;
use cli::{bin, run_ok, scratch};

/// Serves `root` on 127.0.0.1 (a free port) from a background thread; returns the port.
fn serve(root: PathBuf) -> u16 {
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let port = listener.local_addr().unwrap().port();
    std::thread::spawn(move || {
        for stream in listener.incoming().flatten() {
            let mut reader = BufReader::new(stream.try_clone().unwrap());
            let mut line = String::new();
            if reader.read_line(&mut line).is_err() {
                continue;
            }
            while let Ok(n) = reader.read_line(&mut String::new()) {
                if n <= 2 {
                    break;
                }
            }
            let path = line
                .split_whitespace()
                .nth(1)
                .unwrap_or("/")
                .split('?')
                .next()
                .unwrap_or("/")
                .trim_start_matches('/')
                .to_string();
            let file = root.join(if path.is_empty() { "index.html" } else { &path });
            let mut s = stream;
            match std::fs::read(&file) {
                Ok(body) if !path.contains("..") => {
                    let kind = match file.extension().and_then(|e| e.to_str()) {
                        Some("html") => "text/html",
                        Some("js") => "text/javascript",
                        Some("json") => "application/json",
                        _ => "application/octet-stream",
                    };
                    let _ = write!(
                        s,
                        "HTTP/1.1 200 OK\r\nContent-Type: {kind}\r\nContent-Length: {}\r\nConnection: close\r\n\r\n",
                        body.len()
                    );
                    let _ = s.write_all(&body);
                }
                _ => {
                    let _ = write!(s, "HTTP/1.1 404 Not Found\r\nContent-Length: 0\r\nConnection: close\r\n\r\n");
                }
            }
        }
    });
    port
}

fn screenshot(port: u16, out: &Path, profile: &Path) -> image::RgbImage {
    let status = Command::new("chromium")
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
        ])
        .args([
            "--disable-component-update",
            "--disable-sync",
            "--use-angle=swiftshader",
            "--enable-unsafe-swiftshader",
        ])
        .args(["--window-size=800,600", "--virtual-time-budget=15000", "--hide-scrollbars"])
        .arg(format!("--user-data-dir={}", profile.display()))
        .arg(format!("--screenshot={}", out.display()))
        .arg(format!("http://127.0.0.1:{port}/index.html"))
        .output()
        .unwrap();
    assert!(out.is_file(), "no screenshot: {}", String::from_utf8_lossy(&status.stderr));
    image::open(out).unwrap().to_rgb8()
}

/// Pixels much brighter than the median of their 9x9 neighbourhood: sparkles, not shading.
fn sparkle_pixels(img: &image::RgbImage) -> Vec<(u32, u32)> {
    let (w, h) = img.dimensions();
    let lum = |x: u32, y: u32| {
        let p = img.get_pixel(x, y);
        (p[0] as f32 + p[1] as f32 + p[2] as f32) / 3.0
    };
    let mut out = Vec::new();
    // The page's controls sit in the top-left corner.
    for y in 4..h - 4 {
        for x in 4..w - 4 {
            if x < 320 && y < 100 {
                continue;
            }
            let v = lum(x, y);
            if v < 120.0 {
                continue;
            }
            let mut n: Vec<f32> = (0..81).map(|k| lum(x + k % 9 - 4, y + k / 9 - 4)).collect();
            n.sort_by(f32::total_cmp);
            if v - n[40] > 60.0 {
                out.push((x, y));
            }
        }
    }
    out
}

const LIGHT: [f64; 3] = [0.5, 0.8, 0.3];
const VIEW: [f64; 3] = [0.0, 0.3, 1.0];

/// Bakes the sample sphere under LIGHT, seen along VIEW, into `exr`.
fn bake_sphere(exr: &Path) {
    let v = |d: [f64; 3]| format!("{},{},{}", d[0], d[1], d[2]);
    run_ok(
        bin()
            .args([
                "bake",
                "--mesh",
                "meshes/sphere.glb",
                "--resolution",
                "512",
                "--light-dir",
                &v(LIGHT),
                "--view-dir",
                &v(VIEW),
            ])
            .arg("--out")
            .arg(exr),
    );
}

/// How many of `sparkles` lie within 0.6 sphere radii of where the map puts the highlight: the
/// texels whose normal is the half vector, seen through the page's orthographic camera (along the
/// view, Y up, half-height = half the box diagonal of the sphere of radius 0.5).
fn near_highlight(sparkles: &[(u32, u32)], w: f64, h: f64) -> usize {
    let (l, v) = (DVec3::from(LIGHT).normalize(), DVec3::from(VIEW).normalize());
    let half = (l + v).normalize();
    let x_axis = DVec3::Y.cross(v).normalize();
    let y_axis = v.cross(x_axis);
    let scale = (h / 2.0) / (3f64.sqrt() / 2.0);
    let (hx, hy) = (w / 2.0 + 0.5 * half.dot(x_axis) * scale, h / 2.0 - 0.5 * half.dot(y_axis) * scale);
    let sphere_px = 0.5 * scale;
    sparkles
        .iter()
        .filter(|&&(x, y)| ((x as f64 - hx).powi(2) + (y as f64 - hy).powi(2)).sqrt() < 0.6 * sphere_px)
        .count()
}

/// The three.js built into the binary is, byte for byte, the version `package-lock.json` pins
/// (as `npm ci` installs it).
#[test]
#[ignore = "needs `npm ci` in src/viewer; .ci/run runs it"]
fn the_built_in_three_js_is_the_pinned_release() {
    let lock: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string("src/viewer/package-lock.json").unwrap()).unwrap();
    let pinned = lock["packages"]["node_modules/three"]["version"].as_str().unwrap().to_string();
    let installed: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string("src/viewer/node_modules/three/package.json").expect("npm ci in src/viewer first"),
    )
    .unwrap();
    assert_eq!(installed["version"].as_str(), Some(pinned.as_str()));
    for (file, built_in) in sparklebake::viewer::THREE_FILES {
        let npm = std::fs::read(Path::new("src/viewer/node_modules/three").join(file)).unwrap();
        assert!(npm == built_in, "src/viewer/three/{file} is not three.js {pinned}'s");
    }
    let licence = std::fs::read("src/viewer/node_modules/three/LICENSE").unwrap();
    assert_eq!(licence, std::fs::read("src/viewer/three/LICENSE").unwrap());
}

#[test]
#[ignore = "needs chromium; .ci/run installs it"]
fn viewer_shows_sparkles_where_the_map_says_and_none_when_it_is_zeroed() {
    let chromium = Command::new("chromium").arg("--version").output().is_ok_and(|o| o.status.success());
    assert!(chromium, "chromium is missing; install it as .ci/run does");
    let dir = scratch("viewer");
    let exr = dir.join("bake/s.exr");
    bake_sphere(&exr);
    let page = dir.join("page");
    run_ok(bin().arg("viewer").arg(&exr).arg("--out").arg(&page));
    let port = serve(page.clone());
    let shot = screenshot(port, &dir.join("shot.png"), &dir.join("profile1"));
    let sparkles = sparkle_pixels(&shot);
    assert!(sparkles.len() > 100, "only {} sparkle pixels", sparkles.len());
    let near = near_highlight(&sparkles, shot.width() as f64, shot.height() as f64);
    assert!(near * 2 > sparkles.len(), "{near} of {} sparkle pixels near the highlight", sparkles.len());
    // The same page with the map zeroed shows the shading and no sparkle.
    let zeros = vec![0u8; std::fs::metadata(page.join("layers.bin")).unwrap().len() as usize];
    std::fs::write(page.join("layers.bin"), zeros).unwrap();
    let shot = screenshot(port, &dir.join("zeroed.png"), &dir.join("profile2"));
    let left = sparkle_pixels(&shot).len();
    assert!(left < 5, "{left} sparkle pixels with the map zeroed");
    std::fs::remove_dir_all(&dir).ok();
}

/// `preview` renders the same view without a browser: sparkles present and near the highlight.
#[test]
fn preview_png_shows_the_sparkles_near_the_highlight() {
    let dir = scratch("preview");
    let exr = dir.join("s.exr");
    bake_sphere(&exr);
    run_ok(bin().arg("preview").arg(&exr).args(["--size", "600"]));
    let img = image::open(dir.join("s.render.png")).unwrap().to_rgb8();
    assert_eq!(img.dimensions(), (600, 600));
    let sparkles = sparkle_pixels(&img);
    assert!(sparkles.len() > 50, "only {} sparkle pixels", sparkles.len());
    let near = near_highlight(&sparkles, 600.0, 600.0);
    assert!(near * 2 > sparkles.len(), "{near} of {} sparkle pixels near the highlight", sparkles.len());
    std::fs::remove_dir_all(&dir).ok();
}
