//! kbref's conformance survey, Rust crates: `kbref-survey-rust OUT FILE.json...` writes, for each
//! implementation, OUT/<implementation>/<stem>.pixels.csv and <stem>.backward_exact.csv in the
//! form `kbref check` reads (`unsupported` where the crate returns an error), and prints one JSON
//! line per API probe. Paper-convention files are converted to KB4 here, as a user would:
//! fx = k1·mu, fy = k1·mv, cx = u0, cy = v0, KB4 k_n = paper k_(n+1)/k1 (p23 files are skipped:
//! KB4 has no asymmetric terms). Pixel (0, 0) is the centre of the top-left pixel in both crates.
use std::fmt::Write as _;
use std::fs;
use std::path::Path;

use apex_camera_models::{CameraModel as _, DistortionModel, KannalaBrandtCamera, PinholeParams};
use camera_intrinsic_model::{CameraModel as _, GenericModel, KannalaBrandt4};
use serde_json::Value;

/// KB4 parameters [fx, fy, cx, cy, k1, k2, k3, k4] of a conformance file, or None for p23.
fn kb4(case: &Value) -> Option<[f64; 8]> {
    let p = &case["params"];
    let g = |n: &str| p[n].as_f64().unwrap();
    if case["convention"].as_str() == Some("kb4") {
        return Some([g("fx"), g("fy"), g("cx"), g("cy"), g("k1"), g("k2"), g("k3"), g("k4")]);
    }
    if case["model"].as_str() == Some("p23") {
        return None;
    }
    let k1 = g("k1");
    Some([k1 * g("mu"), k1 * g("mv"), g("u0"), g("v0"), g("k2") / k1, g("k3") / k1, g("k4") / k1, g("k5") / k1])
}

fn rows(case: &Value, key: &str) -> Vec<Vec<f64>> {
    case[key].as_array().unwrap().iter()
        .map(|r| r.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect()).collect()
}

fn theta_phi(x: f64, y: f64, z: f64) -> (f64, f64) {
    (x.hypot(y).atan2(z), y.atan2(x))
}

fn write_csv(path: &Path, cols: &str, out: &[Option<(f64, f64)>]) {
    let mut s = String::from(cols);
    s.push('\n');
    for r in out {
        match r {
            Some((a, b)) if a.is_finite() && b.is_finite() => writeln!(s, "{a:?},{b:?}").unwrap(),
            _ => s.push_str("unsupported,unsupported\n"),
        }
    }
    fs::write(path, s).unwrap();
}

/// camera-intrinsic-model: KannalaBrandt4::new(params, w, h), CameraModel::project_one and
/// unproject_one (project/unproject add an image-bounds check, which the survey does not want).
fn cim(c: &[f64; 8]) -> KannalaBrandt4<f64> {
    KannalaBrandt4::new(&na34::DVector::from_row_slice(c), 4096, 4096)
}

fn cim_forward(c: &[f64; 8], pts: &[Vec<f64>]) -> Vec<Option<(f64, f64)>> {
    let m = cim(c);
    pts.iter().map(|p| {
        let uv = m.project_one(&na34::Vector3::new(p[0], p[1], p[2]));
        Some((uv[0], uv[1]))
    }).collect()
}

fn cim_backward(c: &[f64; 8], px: &[Vec<f64>]) -> Vec<Option<(f64, f64)>> {
    let m = cim(c);
    px.iter().map(|q| {
        let r = m.unproject_one(&na34::Vector2::new(q[0], q[1]));
        Some(theta_phi(r[0], r[1], r[2]))
    }).collect()
}

/// apex-camera-models: KannalaBrandtCamera::new(PinholeParams, DistortionModel::KannalaBrandt),
/// CameraModel::project and unproject (Result: an error is a refusal).
fn apex(c: &[f64; 8]) -> KannalaBrandtCamera {
    KannalaBrandtCamera::new(PinholeParams::new(c[0], c[1], c[2], c[3]).unwrap(),
                             DistortionModel::KannalaBrandt { k1: c[4], k2: c[5], k3: c[6], k4: c[7] }).unwrap()
}

fn apex_forward(c: &[f64; 8], pts: &[Vec<f64>]) -> Vec<Option<(f64, f64)>> {
    let m = apex(c);
    pts.iter().map(|p| m.project(&na33::Vector3::new(p[0], p[1], p[2])).ok().map(|uv| (uv[0], uv[1]))).collect()
}

fn apex_backward(c: &[f64; 8], px: &[Vec<f64>]) -> Vec<Option<(f64, f64)>> {
    let m = apex(c);
    px.iter().map(|q| m.unproject(&na33::Vector2::new(q[0], q[1])).ok().map(|r| theta_phi(r[0], r[1], r[2]))).collect()
}

type Run = fn(&[f64; 8], &[Vec<f64>]) -> Vec<Option<(f64, f64)>>;
const IMPLEMENTATIONS: [(&str, Run, Run); 2] = [
    ("camera-intrinsic-model", cim_forward, cim_backward),
    ("apex-camera-models", apex_forward, apex_backward),
];

fn show(r: &Option<(f64, f64)>) -> String {
    match r { Some((a, b)) => format!("({a:?}, {b:?})"), None => "refused (error)".into() }
}

/// API probes (survey.md's probe table): an unknown model name, the on-axis point and pixel.
fn probes(c: &[f64; 8]) {
    let line = |imp: &str, probe: &str, result: String| {
        println!("{}", serde_json::json!({"implementation": imp, "probe": probe, "result": result}));
    };
    let unknown: Result<GenericModel<f64>, _> = "kb5".parse();
    line("camera-intrinsic-model", "unknown model name",
         format!("GenericModel::from_str(\"kb5\") → {}", if unknown.is_err() { "Err (refused)" } else { "Ok (accepted!)" }));
    let wrong = KannalaBrandtCamera::new(PinholeParams::new(c[0], c[1], c[2], c[3]).unwrap(), DistortionModel::FOV { w: 0.5 });
    let got = match &wrong {
        Ok(m) => format!("Ok (accepted; project (0.5, 0.25, 1) → {}, and with every k = 0 {})",
                         show(&m.project(&na33::Vector3::new(0.5, 0.25, 1.0)).ok().map(|v| (v[0], v[1]))),
                         show(&apex_forward(&[c[0], c[1], c[2], c[3], 0.0, 0.0, 0.0, 0.0], &[vec![0.5, 0.25, 1.0]])[0])),
        Err(e) => format!("Err (refused: {e})"),
    };
    line("apex-camera-models", "unknown model name",
         format!("a typed enum, no names; KannalaBrandtCamera::new with DistortionModel::FOV {{ w: 0.5 }} → {got}"));
    for (name, f, b) in IMPLEMENTATIONS {
        let fw = f(c, &[vec![0.0, 0.0, 2.5]]);
        let bw = b(c, &[vec![c[2], c[3]]]);
        line(name, "on-axis point", format!("project (0, 0, 2.5) → {} (cx, cy = {:?}, {:?}); unproject (cx, cy) → θ, φ = {}",
                                             show(&fw[0]), c[2], c[3], show(&bw[0])));
    }
    line("camera-intrinsic-model", "tolerance and ε options",
         "none: the on-axis branch (√(x² + y²) ≤ 1e-6, absolute) and 50 bisection steps over [0, π] are fixed".into());
    line("apex-camera-models", "tolerance and ε options",
         "none: GEOMETRIC_PRECISION = 1e-6 (absolute, on z and on √(x² + y²)), 10 Newton steps to 1e-6 are fixed".into());
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if args.len() < 3 {
        eprintln!("usage: kbref-survey-rust OUT FILE.json...");
        std::process::exit(2);
    }
    let out = Path::new(&args[1]);
    let mut probed = false;
    for file in &args[2..] {
        let path = Path::new(file);
        let case: Value = serde_json::from_str(&fs::read_to_string(path).unwrap()).unwrap();
        let Some(c) = kb4(&case) else { continue };
        let stem = path.file_stem().unwrap().to_str().unwrap();
        let (pts, px) = (rows(&case, "points"), rows(&case, "query_pixels"));
        for (name, f, b) in IMPLEMENTATIONS {
            let d = out.join(name);
            fs::create_dir_all(&d).unwrap();
            write_csv(&d.join(format!("{stem}.pixels.csv")), "u,v", &f(&c, &pts));
            write_csv(&d.join(format!("{stem}.backward_exact.csv")), "theta,phi", &b(&c, &px));
        }
        if !probed && stem == "fisheye190_p9_kb4" {
            probes(&c);
            probed = true;
        }
    }
}
