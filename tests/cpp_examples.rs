//! The C++ examples are tests: gridffi is packaged, the CMake project in `cpp_examples/` is
//! built twice (plain, and with AddressSanitizer + UBSan, linked against a libgridcore built
//! with AddressSanitizer by nightly Rust) with -Wall -Wextra -Wpedantic -Werror, and each
//! example runs and is compared with `semgrid layers` on the same scan.
//! Needs cmake (and libpcl-dev, Debian's ROS 1 packages for those examples): `.ci/run` installs
//! them; where a tool is missing the test prints a notice and skips that part, and under
//! `CI=true` it fails instead.

#[path = "common/process.rs"]
mod process;

use process::run;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

/// Skips a part whose tool is missing: a notice outside CI, a failure under `CI=true`, where
/// `.ci/run` installs everything and a missing tool is a broken set-up.
fn notice(msg: &str) {
    assert!(
        std::env::var("CI").as_deref() != Ok("true"),
        "{msg} (CI=true: every dependency must be there)"
    );
    // Straight to stderr: libtest captures only the print macros.
    let _ = writeln!(std::io::stderr(), "NOTICE: {msg}");
}

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn target_dir() -> PathBuf {
    std::env::var_os("CARGO_TARGET_DIR").map_or_else(|| root().join("target"), PathBuf::from)
}

/// `c` with `ORT_DYLIB_PATH` set for the C ABI's segmenter (which fetches nothing itself): the
/// ONNX Runtime that semgrid uses.
fn with_runtime(c: &mut Command) -> &mut Command {
    #[cfg(feature = "infer")]
    c.env("ORT_DYLIB_PATH", semgrid::runtime::library().unwrap());
    c
}

fn have(tool: &str) -> bool {
    Command::new(tool)
        .arg("--version")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok()
}

struct Built {
    plain: PathBuf,
    asan: PathBuf,
    scan: PathBuf,
    expected: PathBuf,
    expected_polar: PathBuf,
    _dir: tempfile::TempDir,
}

/// Packages gridffi, builds both CMake trees and prepares a scan with its expected layers,
/// once for all tests here. `None` when cmake is missing.
fn built() -> Option<&'static Built> {
    static B: OnceLock<Option<Built>> = OnceLock::new();
    B.get_or_init(|| {
        if !have("cmake") {
            notice("cmake not installed; C++ example tests skipped (see .ci/run for the packages)");
            return None;
        }
        // Both packages have the segmenter when semgrid has inference (its default feature).
        let features = if cfg!(feature = "infer") { "infer" } else { "" };
        let pkg = target_dir().join("gridcore-pkg");
        run(
            Command::new("bash")
                .arg(root().join("gridffi/package.sh"))
                .arg(&pkg)
                .env("GRIDCORE_FEATURES", features),
            "gridffi/package.sh",
        );
        // The sanitizer build links a libgridcore built with AddressSanitizer too (nightly
        // Rust), so that the Rust side of every call is checked, not only the C++ side.
        let asan_pkg = target_dir().join("gridcore-pkg-asan");
        let nightly = Command::new("cargo")
            .args(["+nightly", "--version"])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status()
            .is_ok_and(|s| s.success());
        let asan_lib = if nightly {
            run(
                Command::new("bash")
                    .arg(root().join("gridffi/package.sh"))
                    .arg(&asan_pkg)
                    .env("GRIDCORE_SANITIZE", "address")
                    .env("GRIDCORE_FEATURES", features),
                "GRIDCORE_SANITIZE=address gridffi/package.sh",
            );
            &asan_pkg
        } else {
            notice("no nightly Rust toolchain; the sanitizer build links the plain libgridcore (rustup toolchain install nightly)");
            &pkg
        };
        let mut dirs = Vec::new();
        for (name, sanitize, prefix) in [
            ("cpp-build", "OFF", &pkg),
            ("cpp-build-asan", "ON", asan_lib),
        ] {
            let dir = target_dir().join(name);
            run(
                Command::new("cmake")
                    .arg("-S")
                    .arg(root().join("cpp_examples"))
                    .arg("-B")
                    .arg(&dir)
                    .arg(format!("-DCMAKE_PREFIX_PATH={}", prefix.display()))
                    // Explicitly: a cached gridcore_DIR would outlive a change of prefix.
                    .arg(format!(
                        "-Dgridcore_DIR={}",
                        prefix.join("lib/cmake/gridcore").display()
                    ))
                    .arg("-DCMAKE_BUILD_TYPE=Release")
                    .arg(format!("-DGRIDCORE_EXAMPLES_SANITIZE={sanitize}")),
                "cmake configure",
            );
            run(
                Command::new("cmake").arg("--build").arg(&dir).arg("-j2"),
                "cmake --build",
            );
            dirs.push(dir);
        }
        let dir = tempfile::tempdir().unwrap();
        let sim = dir.path().join("sim");
        let semgrid = env!("CARGO_BIN_EXE_semgrid");
        run(
            Command::new(semgrid)
                .args(["simulate", "--scans", "1", "--seed", "3", "--out"])
                .arg(&sim),
            "simulate",
        );
        let scan = sim.join("sequences/00/velodyne/000000.bin");
        let expected = dir.path().join("expected.npy");
        let expected_polar = dir.path().join("expected_polar.npy");
        run(
            Command::new(semgrid)
                .arg("layers")
                .arg(&scan)
                .arg("-o")
                .arg(&expected),
            "semgrid layers",
        );
        run(
            Command::new(semgrid)
                .arg("layers")
                .arg(&scan)
                .arg("-o")
                .arg(&expected_polar)
                .args(["--mode", "polar"]),
            "semgrid layers --mode polar",
        );
        Some(Built {
            asan: dirs.pop().unwrap(),
            plain: dirs.pop().unwrap(),
            scan,
            expected,
            expected_polar,
            _dir: dir,
        })
    })
    .as_ref()
}

/// The float data of a (5, 501, 1001) .npy, from whichever writer.
fn npy_data(path: &Path) -> Vec<u8> {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let npy = npyz::NpyFile::new(&bytes[..]).unwrap();
    assert_eq!(npy.shape(), &[5, 501, 1001], "{}", path.display());
    npy.into_vec::<f32>()
        .unwrap()
        .iter()
        .flat_map(|v| v.to_bits().to_le_bytes())
        .collect()
}

fn same_layers(out_dir: &Path, expected: &Path) {
    assert!(
        npy_data(&out_dir.join("layers.npy")) == npy_data(expected),
        "{} differs from semgrid layers",
        out_dir.display()
    );
}

#[test]
fn bad_input_returns_status_codes_under_asan_and_ubsan() {
    let Some(b) = built() else { return };
    let out = run(
        with_runtime(&mut Command::new(b.asan.join("bad_input"))).arg(root().join("models")),
        "bad_input (ASan + UBSan)",
    );
    assert!(out.contains(" passed, 0 failed"), "{out}");
}

/// `semgrid predict` of the scan's exact layers with the demo model on 2 threads, and the
/// probabilities: what the segmenter through the C ABI must give.
#[cfg(feature = "infer")]
fn predicted(b: &Built) -> &'static (PathBuf, PathBuf, tempfile::TempDir) {
    static P: OnceLock<(PathBuf, PathBuf, tempfile::TempDir)> = OnceLock::new();
    P.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let layers = dir.path().join("layers");
        std::fs::create_dir_all(&layers).unwrap();
        std::fs::copy(&b.expected, layers.join("000000.npy")).unwrap();
        let (pred, probs) = (dir.path().join("pred"), dir.path().join("probs"));
        run(
            Command::new(env!("CARGO_BIN_EXE_semgrid"))
                .arg("predict")
                .arg(root().join("models/demo-m3l-ido.onnx"))
                .arg(&layers)
                .arg("-o")
                .arg(&pred)
                .arg("--probabilities")
                .arg(&probs)
                .args(["--provider", "cpu", "--threads", "2"]),
            "semgrid predict",
        );
        (pred.join("000000.npy"), probs.join("000000.npy"), dir)
    })
}

#[cfg(feature = "infer")]
#[test]
fn segment_equals_semgrid_predict_under_asan() {
    let Some(b) = built() else { return };
    let (pred, probs, _) = predicted(b);
    let out = tempfile::tempdir().unwrap();
    let text = run(
        with_runtime(&mut Command::new(b.asan.join("segment")))
            .arg(root().join("models/demo-m3l-ido.onnx"))
            .arg(&b.scan)
            .arg(out.path())
            .args(["exact", "--probabilities"]),
        "segment (ASan + UBSan)",
    );
    assert!(
        text.contains("provider cpu") && text.contains("road="),
        "{text}"
    );
    let read = |p: &Path| std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    let (got, want) = (read(&out.path().join("classes.npy")), read(pred));
    let (g, w) = (
        npyz::NpyFile::new(&got[..]).unwrap(),
        npyz::NpyFile::new(&want[..]).unwrap(),
    );
    assert_eq!(g.shape(), &[501, 1001]);
    assert!(
        g.into_vec::<u8>().unwrap() == w.into_vec::<u8>().unwrap(),
        "the C ABI's classes differ from semgrid predict"
    );
    let (got, want) = (read(&out.path().join("probabilities.npy")), read(probs));
    let g = npyz::NpyFile::new(&got[..]).unwrap();
    assert_eq!(g.shape(), &[12, 501, 1001]);
    let w = npyz::NpyFile::new(&want[..])
        .unwrap()
        .into_vec::<f32>()
        .unwrap();
    let g = g.into_vec::<f32>().unwrap();
    assert!(
        g.iter().zip(&w).all(|(a, b)| a.to_bits() == b.to_bits()),
        "the C ABI's probabilities differ from semgrid predict --probabilities"
    );
}

#[test]
fn the_ros_nodes_cloud_check_refuses_malformed_clouds_under_asan() {
    let Some(b) = built() else { return };
    let out = run(
        &mut Command::new(b.asan.join("cloud_check_test")),
        "cloud_check_test (ASan + UBSan)",
    );
    assert!(out.contains(" passed, 0 failed"), "{out}");
}

#[test]
fn minimal_equals_semgrid_layers_in_both_modes_and_on_threads_under_asan() {
    let Some(b) = built() else { return };
    for (mode, expected) in [("exact", &b.expected), ("polar", &b.expected_polar)] {
        let out = tempfile::tempdir().unwrap();
        run(
            Command::new(b.asan.join("minimal"))
                .arg(&b.scan)
                .arg(out.path())
                .arg(mode),
            "minimal (ASan + UBSan)",
        );
        same_layers(out.path(), expected);
        // The scan in 2 and 3 parts on as many threads: the same layers.
        for threads in ["2", "3"] {
            let split = tempfile::tempdir().unwrap();
            run(
                Command::new(b.asan.join("minimal"))
                    .arg(&b.scan)
                    .arg(split.path())
                    .args([mode, "--threads", threads]),
                "minimal --threads (ASan + UBSan)",
            );
            same_layers(split.path(), expected);
        }
        for layer in ["intensity", "observability"] {
            let pgm = std::fs::read(out.path().join(format!("{layer}.pgm"))).unwrap();
            assert!(pgm.starts_with(b"P5\n1001 501\n255\n") && pgm.len() == 16 + 501 * 1001);
        }
    }
}

/// A misspelt mode, an unknown argument or an option without a whole number in its range is
/// refused with the usage line and status 2, before anything is written (they used to fall
/// back silently: `polr` computed exact mode, `--threads abc` one thread).
#[test]
fn the_examples_refuse_a_misspelt_mode_or_a_bad_option() {
    let Some(b) = built() else { return };
    let cases: [(&str, &[&str], &str); 8] = [
        ("minimal", &["polr"], "unknown argument 'polr'"),
        (
            "minimal",
            &["polar", "--threads", "abc"],
            "--threads: expected a whole number from 1 to 16, got 'abc'",
        ),
        ("minimal", &["--threads", "17"], "got '17'"),
        (
            "minimal",
            &["exact", "--bench"],
            "--bench: expected a whole number from 1 to 1000000 after it",
        ),
        ("minimal", &["exact", "polar"], "exact and polar both given"),
        (
            "plain_exact",
            &["--bench", "5x"],
            "--bench: expected a whole number from 1 to 1000000, got '5x'",
        ),
        ("plain_exact", &["exact"], "unknown argument 'exact'"),
        (
            "minimal_shared",
            &["--thread", "2"],
            "unknown argument '--thread'",
        ),
    ];
    for (exe, args, message) in cases {
        let out = tempfile::tempdir().unwrap();
        let result = Command::new(b.plain.join(exe))
            .arg(&b.scan)
            .arg(out.path())
            .args(args)
            .output()
            .unwrap_or_else(|e| panic!("{exe}: cannot start: {e}"));
        let stderr = String::from_utf8_lossy(&result.stderr);
        assert_eq!(result.status.code(), Some(2), "{exe} {args:?}: {stderr}");
        assert!(
            stderr.contains(message) && stderr.contains("usage: "),
            "{exe} {args:?}: {stderr}"
        );
        assert!(
            std::fs::read_dir(out.path()).unwrap().next().is_none(),
            "{exe} {args:?} wrote into its output directory"
        );
    }
}

#[test]
fn minimal_against_the_shared_library_equals_semgrid_layers() {
    let Some(b) = built() else { return };
    let out = tempfile::tempdir().unwrap();
    let text = run(
        Command::new(b.plain.join("minimal_shared"))
            .arg(&b.scan)
            .arg(out.path())
            .arg("exact"),
        "minimal_shared",
    );
    assert!(text.contains("points"), "{text}");
    same_layers(out.path(), &b.expected);
}

/// The shared real scans (six KITTI HDL-64E, one RELLIS-3D Ouster), where this checkout has
/// `../shared` beside it (CI always has).
fn shared_scans() -> Vec<PathBuf> {
    let data = root().join("../shared/data");
    let mut scans = Vec::new();
    for dir in [
        "kitti-velodyne-unlabelled-6frames/sequences/unknown/velodyne",
        "rellis3d-00000-000104/sequences/00000/velodyne",
    ] {
        let Ok(entries) = std::fs::read_dir(data.join(dir)) else {
            notice(&format!(
                "../shared/data/{dir} not found; its scans skipped"
            ));
            continue;
        };
        let mut bins: Vec<PathBuf> = entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "bin"))
            .collect();
        bins.sort();
        scans.extend(bins);
    }
    scans
}

/// `cpp_examples/plain_exact`, the plain program that docs/performance.md compares exact mode's speed
/// with, gives exact mode's layers bit for bit: on the simulated scan and the shared real ones.
/// (It is written from the definitions and calls no gridcore function, so this is also an
/// independent check of exact mode on whole scans.)
#[test]
fn the_plain_program_gives_exact_modes_layers() {
    let Some(b) = built() else { return };
    let dir = tempfile::tempdir().unwrap();
    let mut scans = vec![(b.scan.clone(), b.expected.clone())];
    for (k, scan) in shared_scans().into_iter().enumerate() {
        let expected = dir.path().join(format!("{k}.npy"));
        run(
            Command::new(env!("CARGO_BIN_EXE_semgrid"))
                .arg("layers")
                .arg(&scan)
                .arg("-o")
                .arg(&expected),
            "semgrid layers",
        );
        scans.push((scan, expected));
    }
    for (scan, expected) in &scans {
        let out = tempfile::tempdir().unwrap();
        run(
            Command::new(b.plain.join("plain_exact"))
                .arg(scan)
                .arg(out.path()),
            "plain_exact",
        );
        assert!(
            npy_data(&out.path().join("layers.npy")) == npy_data(expected),
            "plain_exact's layers of {} differ from semgrid layers",
            scan.display()
        );
    }
    // The bench line's format, which docs/performance.md's comparison reads.
    let text = run(
        Command::new(b.plain.join("plain_exact"))
            .arg(&b.scan)
            .arg(dir.path())
            .args(["--bench", "2"]),
        "plain_exact --bench",
    );
    assert!(
        text.lines().last().is_some_and(
            |l| l.starts_with("layers mode=plain points=") && l.contains(" median_ms=")
        ),
        "{text}"
    );
}

#[test]
fn minimal_is_clean_under_valgrind() {
    let Some(b) = built() else { return };
    if !have("valgrind") {
        return notice("valgrind not installed; skipped");
    }
    for (mode, expected) in [("exact", &b.expected), ("polar", &b.expected_polar)] {
        let out = tempfile::tempdir().unwrap();
        run(
            Command::new("valgrind")
                .args([
                    "--error-exitcode=1",
                    "--leak-check=full",
                    "--errors-for-leak-kinds=definite",
                    "-q",
                ])
                .arg(b.plain.join("minimal"))
                .arg(&b.scan)
                .arg(out.path())
                .arg(mode),
            &format!("minimal {mode} under valgrind"),
        );
        same_layers(out.path(), expected);
    }
}

#[test]
fn pcl_example_reads_the_cloud_in_place_under_asan() {
    let Some(b) = built() else { return };
    let exe = b.asan.join("pcl_example");
    if !exe.exists() {
        return notice("PCL not found by CMake; pcl_example skipped (apt-get install libpcl-dev)");
    }
    let out = tempfile::tempdir().unwrap();
    let text = run(
        Command::new(&exe).arg(&b.scan).arg(out.path()),
        "pcl_example (ASan + UBSan)",
    );
    assert!(text.contains("stride 32, intensity at byte 16"), "{text}");
    same_layers(out.path(), &b.expected);

    // The same scan as an ASCII .pcd (Rust's shortest round-trip float formatting): same layers.
    let bytes = std::fs::read(&b.scan).unwrap();
    let n = bytes.len() / 16;
    let mut pcd = format!(
        "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z intensity\nSIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 1\nWIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA ascii\n"
    );
    for rec in bytes.chunks_exact(16) {
        let v: Vec<String> = rec
            .chunks_exact(4)
            .map(|c| format!("{:?}", f32::from_le_bytes(c.try_into().unwrap())))
            .collect();
        pcd.push_str(&v.join(" "));
        pcd.push('\n');
    }
    let pcd_path = out.path().join("scan.pcd");
    std::fs::write(&pcd_path, pcd).unwrap();
    let out2 = tempfile::tempdir().unwrap();
    run(
        Command::new(&exe).arg(&pcd_path).arg(out2.path()),
        "pcl_example on a .pcd",
    );
    same_layers(out2.path(), &b.expected);
}

#[test]
fn an_install_prefix_works_with_pkg_config() {
    let Some(b) = built() else { return };
    if !have("pkg-config") {
        return notice("pkg-config not installed; skipped");
    }
    // A second, separate prefix, as `gridffi/package.sh /usr/local` would make, without the
    // segmenter: the header's declarations without GRIDCORE_INFER are compiled here.
    let prefix = tempfile::tempdir().unwrap();
    run(
        Command::new("bash")
            .arg(root().join("gridffi/package.sh"))
            .arg(prefix.path())
            .env_remove("GRIDCORE_FEATURES"),
        "package.sh PREFIX",
    );
    let flags = run(
        Command::new("pkg-config")
            .args(["--cflags", "--libs", "gridcore"])
            .env("PKG_CONFIG_PATH", prefix.path().join("lib/pkgconfig")),
        "pkg-config gridcore",
    );
    assert!(!flags.contains("GRIDCORE_INFER"), "{flags}");
    // pkg-config's -lgridcore links the shared library (the CMake targets cover the static one).
    let compile = |source: &str, exe: &Path| {
        let mut cc = Command::new("c++");
        cc.args([
            "-std=c++17",
            "-O2",
            "-Wall",
            "-Wextra",
            "-Wpedantic",
            "-Werror",
            "-o",
        ])
        .arg(exe)
        .arg(root().join("cpp_examples").join(source))
        .args(flags.split_whitespace());
        run(&mut cc, &format!("c++ {source} with pkg-config flags"));
    };
    let exe = prefix.path().join("minimal_pc");
    compile("minimal.cpp", &exe);
    let out = tempfile::tempdir().unwrap();
    let lib = prefix.path().join("lib");
    run(
        Command::new(&exe)
            .arg(&b.scan)
            .arg(out.path())
            .env("LD_LIBRARY_PATH", &lib),
        "minimal built with pkg-config",
    );
    same_layers(out.path(), &b.expected);
    let bad = prefix.path().join("bad_input_pc");
    compile("bad_input.cpp", &bad);
    let text = run(
        Command::new(&bad).env("LD_LIBRARY_PATH", &lib),
        "bad_input without the segmenter",
    );
    assert!(text.contains(" passed, 0 failed"), "{text}");
}

/// Every process of the ROS test, each in its own process group, killed when the test ends,
/// pass or fail; plus whatever matches `orphans` (roscore starts rosmaster in a session of its
/// own, out of reach of its group).
struct Group(Vec<std::process::Child>, Vec<String>);

impl Drop for Group {
    fn drop(&mut self) {
        for pattern in &self.1 {
            let _ = Command::new("pkill")
                .args(["-TERM", "-f", pattern])
                .status();
        }
        for c in &mut self.0 {
            // SAFETY: kill(2) on the child's own process group, which we created.
            unsafe {
                libc::kill(-(c.id() as i32), libc::SIGTERM);
            }
        }
        std::thread::sleep(Duration::from_millis(300));
        for c in &mut self.0 {
            // SAFETY: as above.
            unsafe {
                libc::kill(-(c.id() as i32), libc::SIGKILL);
            }
            let _ = c.wait();
        }
    }
}

#[test]
fn ros1_node_publishes_the_layers_and_the_predicted_grid_of_each_cloud() {
    use std::os::unix::process::CommandExt;
    let Some(b) = built() else { return };
    let node = b.plain.join("ros/gridcore_ros/ros1_node");
    if !node.exists() || !have("roscore") && !Path::new("/usr/bin/roscore").exists() {
        return notice(
            "ROS 1 not found; ros1_node test skipped (apt-get install ros-core-dev python3-rospy)",
        );
    }
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let home = tempfile::tempdir().unwrap();
    let env = |c: &mut Command| {
        with_runtime(c)
            .env("ROS_MASTER_URI", format!("http://127.0.0.1:{port}"))
            .env("ROS_HOME", home.path())
            .env("ROS_LOG_DIR", home.path().join("log"))
            .env("ROS_IP", "127.0.0.1")
            .env("ROS_PACKAGE_PATH", b.plain.join("ros"))
            .process_group(0);
    };
    let log = |name: &str| std::fs::File::create(home.path().join(name)).unwrap();
    let spawn = |mut c: Command, name: &str| {
        env(&mut c);
        c.stdout(log(&format!("{name}.out")))
            .stderr(log(&format!("{name}.err")))
            .spawn()
            .unwrap()
    };
    // The launch file hands its arguments to the node's parameters (no master needed).
    let mut dump = Command::new("roslaunch");
    dump.args([
        "--dump-params",
        "gridcore_ros",
        "gridcore_node.launch",
        "threads:=2",
        "mode:=polar",
        "model:=/models/m.onnx",
        "model_provider:=cpu",
    ]);
    env(&mut dump);
    let params = run(&mut dump, "roslaunch --dump-params");
    for want in [
        "/gridcore/threads: 2",
        "/gridcore/mode: polar",
        "/gridcore/model: /models/m.onnx",
        "/gridcore/model_provider: cpu",
    ] {
        assert!(params.contains(want), "{want} not in:\n{params}");
    }
    // The port is unique to this test, so the pattern matches only its own master.
    let mut group = Group(Vec::new(), vec![format!("rosmaster --core -p {port} ")]);
    let mut roscore = Command::new("roscore");
    roscore.args(["-p", &port.to_string()]);
    group.0.push(spawn(roscore, "roscore"));
    let deadline = Instant::now() + Duration::from_secs(30);
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(
            Instant::now() < deadline,
            "roscore did not start within 30 s"
        );
        std::thread::sleep(Duration::from_millis(200));
    }
    let mut n = Command::new(&node);
    n.args([
        "_input_topic:=points",
        "_mode:=exact",
        "_output_prefix:=grid",
        "_threads:=2",
        "__name:=gridcore",
    ]);
    // With the segmenter: the demo model on 2 CPU threads, as `semgrid predict` ran it.
    #[cfg(feature = "infer")]
    let classes = {
        n.arg(format!(
            "_model:={}",
            root().join("models/demo-m3l-ido.onnx").display()
        ))
        .args(["_model_provider:=cpu", "_model_threads:=2"]);
        Some(predicted(b).0.clone())
    };
    #[cfg(not(feature = "infer"))]
    let classes: Option<PathBuf> = None;
    group.0.push(spawn(n, "node"));
    let py = if Path::new("/usr/bin/python3").exists() {
        "/usr/bin/python3"
    } else {
        "python3"
    };
    let mut publisher = Command::new(py);
    publisher
        .arg(root().join("cpp_examples/ros/publish_scan.py"))
        .arg(&b.scan)
        .args(["points", "velodyne", "20", "hostile"]);
    group.0.push(spawn(publisher, "publisher"));
    let mut check = Command::new(py);
    check
        .arg(root().join("cpp_examples/ros/check_grids.py"))
        .arg(&b.expected)
        .args(["grid", "velodyne", "45", "hostile"])
        .args(classes.iter());
    env(&mut check);
    let mut checker = check
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(90);
    let status = loop {
        if let Some(s) = checker.try_wait().unwrap() {
            break s;
        }
        if Instant::now() > deadline {
            let _ = checker.kill();
            panic!("ROS checker did not finish within 90 s");
        }
        std::thread::sleep(Duration::from_millis(200));
    };
    let out = checker.wait_with_output().unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let node_log = std::fs::read_to_string(home.path().join("node.err")).unwrap_or_default();
    assert!(
        status.success() && text.contains(" passed, 0 failed"),
        "{text}\nnode:\n{node_log}"
    );
}

/// The C ABI's segmenter takes a contract-v2 model as it takes v1: the fixture in both versions
/// gives the same class ids and probabilities through `segment` (ASan + UBSan), bit for bit.
#[cfg(feature = "infer")]
#[test]
fn segment_takes_both_contract_versions_alike_under_asan() {
    let Some(b) = built() else { return };
    let outputs: Vec<(Vec<u8>, Vec<u8>)> = ["fixture-m3l-ido.onnx", "fixture-m3l-ido-v2.onnx"]
        .iter()
        .map(|model| {
            let out = tempfile::tempdir().unwrap();
            run(
                with_runtime(&mut Command::new(b.asan.join("segment")))
                    .arg(root().join("models").join(model))
                    .arg(&b.scan)
                    .arg(out.path())
                    .args(["polar", "--probabilities"]),
                &format!("segment {model} (ASan + UBSan)"),
            );
            let read = |name: &str| std::fs::read(out.path().join(name)).unwrap();
            (read("classes.npy"), read("probabilities.npy"))
        })
        .collect();
    assert!(
        outputs[0].0 == outputs[1].0,
        "classes differ between v1 and v2"
    );
    assert!(
        outputs[0].1 == outputs[1].1,
        "probabilities differ between v1 and v2"
    );
}
