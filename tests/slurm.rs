//! The sharded bake on a real scheduler: `deploy/slurm/submit.sh` queues a 4-task job array and
//! a dependent merge on a running Slurm cluster (`.ci/run` starts a one-node one with
//! `deploy/slurm/local-cluster.sh`); the merged files equal a one-machine bake byte for byte.

use std::process::Command;
use std::time::{Duration, Instant};

#[path = "common/cli.rs"]
mod cli;
use cli::{bin, run_ok, scratch};

#[test]
#[ignore = "needs a running Slurm cluster (SLURM_CONF); .ci/run starts one"]
fn a_job_array_and_its_merge_bake_the_bytes_of_one_machine() {
    let queue = Command::new("sinfo").arg("-h").output();
    assert!(queue.is_ok_and(|o| o.status.success()), "no Slurm cluster answers; start one as .ci/run does");
    let dir = scratch("slurm");
    let mesh = std::fs::canonicalize("meshes/sphere.glb").unwrap();
    let scene = dir.join("scene.toml");
    std::fs::write(
        &scene,
        format!(
            "mesh = {:?}\nresolution = 96\nseed = 5\n[light]\nset = \"ring:35:2\"\n[view]\ndir = [0, 0.3, 1]\n",
            mesh.display().to_string()
        ),
    )
    .unwrap();
    let exe = env!("CARGO_BIN_EXE_sparklebake");
    let out = dir.join("cluster/sphere.exr");
    let said = run_ok(Command::new("deploy/slurm/submit.sh").env("SPARKLEBAKE", exe).arg(&scene).arg("4").arg(&out));
    let id = |what: &str| -> String {
        let line = said.lines().find(|l| l.starts_with(what)).unwrap_or_else(|| panic!("{said}"));
        line.split_whitespace().nth(2).unwrap().to_string()
    };
    let (array, merge) = (id("array job"), id("merge job"));
    let started = Instant::now();
    loop {
        let q = Command::new("squeue").args(["-h", "-j", &format!("{array},{merge}")]).output().unwrap();
        if String::from_utf8_lossy(&q.stdout).trim().is_empty() {
            break;
        }
        assert!(started.elapsed() < Duration::from_secs(300), "jobs still queued after 300 s");
        std::thread::sleep(Duration::from_millis(500));
    }
    let state = Command::new("scontrol").args(["show", "job", &merge]).output().unwrap();
    let state = String::from_utf8_lossy(&state.stdout);
    assert!(state.contains("JobState=COMPLETED"), "merge job: {state}");
    let single = dir.join("single/sphere.exr");
    run_ok(bin().args(["bake", "--quiet", "--scene"]).arg(&scene).arg("--out").arg(&single));
    for ext in ["exr", "glb", "png", "json"] {
        let (a, b) = (out.with_extension(ext), single.with_extension(ext));
        assert!(
            std::fs::read(&a).unwrap() == std::fs::read(&b).unwrap(),
            "{} differs from {}",
            a.display(),
            b.display()
        );
    }
    let shards = std::fs::read_dir(dir.join("cluster/sphere.shards")).unwrap();
    let baked = shards.filter(|e| e.as_ref().unwrap().path().extension().is_some_and(|x| x == "exr")).count();
    assert_eq!(baked, 4);
    std::fs::remove_dir_all(&dir).ok();
}
