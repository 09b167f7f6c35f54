//! The HTML report of `loopcal calibrate` on the bundled PUMA 560 example: it must be one
//! self-contained file (no network references, no scripts) with the expected figures and
//! key numbers, escape user text, and — where Chromium is installed — render headless
//! into a non-blank page whose DOM shows the numbers of result.json.
//!
//! Chromium is looked for as `$LOOPCAL_CHROMIUM`, `/usr/bin/chromium`, or `chromium` /
//! `chromium-browser` on PATH; without it the rendering test prints
//! "SKIPPED: chromium not installed" and passes, except under CI (`CI=true`), where
//! `.ci/run` installs it and its absence fails the test.

use std::collections::HashSet;
use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, ExitStatus};
use std::time::{Duration, Instant};

use serde_json::Value;
use tempfile::TempDir;

/// SVG figures in the PUMA 560 report: per-pose errors (calibration, validation), the
/// standardised residuals (outliers), one error-against-joint plot per joint (6),
/// the cross-validation curve of the parameter selection, correlation heat map, singular
/// values, convergence, residual histogram and normal probability plot.
const PUMA_SVGS: usize = 2 + 1 + 6 + 1 + 1 + 2 + 2;
/// Numbered figures (the six joint plots are one figure).
const PUMA_FIGURES: usize = 10;

const SVG_NS: &str = "xmlns=\"http://www.w3.org/2000/svg\"";

fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// Runs `loopcal calibrate SETUP --out DIR/out`; returns (report.html, result.json, report path).
fn calibrate(setup: &Path, dir: &Path) -> (String, Value, PathBuf) {
    let out = dir.join("out");
    let o = Command::new(env!("CARGO_BIN_EXE_loopcal"))
        .arg("--quiet")
        .arg("calibrate")
        .arg(setup)
        .arg("--out")
        .arg(&out)
        .output()
        .expect("run loopcal");
    assert_eq!(
        o.status.code(),
        Some(0),
        "calibrate failed:\n{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    let path = out.join("report.html");
    let html = std::fs::read_to_string(&path).expect("report.html");
    let json = std::fs::read_to_string(out.join("result.json")).expect("result.json");
    (html, serde_json::from_str(&json).expect("result.json parses"), path)
}

fn puma(tmp: &TempDir) -> (String, Value, PathBuf) {
    calibrate(&repo_root().join("examples/puma560/setup.toml"), tmp.path())
}

/// A length in m formatted as the report shows it.
fn mm(v: f64) -> String {
    format!("{:.4} mm", v * 1e3)
}

fn num(v: &Value, path: &[&str]) -> f64 {
    let mut x = v;
    for k in path {
        x = &x[*k];
    }
    x.as_f64().unwrap_or_else(|| panic!("result.json has no number at {path:?}"))
}

/// Text content of the element with `id` (tags inside stripped), in HTML or a DOM dump.
fn text_of_id(html: &str, id: &str) -> Option<String> {
    let at = html.find(&format!("id=\"{id}\""))?;
    let open = html[..at].rfind('<')?;
    let tag: String = html[open + 1..].chars().take_while(|c| c.is_ascii_alphanumeric()).collect();
    let start = at + html[at..].find('>')? + 1;
    let end = start + html[start..].find(&format!("</{tag}>"))?;
    let mut text = String::new();
    let mut in_tag = false;
    for c in html[start..end].chars() {
        match c {
            '<' => in_tag = true,
            '>' => in_tag = false,
            c if !in_tag => text.push(c),
            _ => {}
        }
    }
    Some(text.trim().to_string())
}

fn ids(html: &str) -> Vec<String> {
    html.split(" id=\"")
        .skip(1)
        .filter_map(|s| s.split('"').next().map(str::to_string))
        .collect()
}

#[test]
fn report_is_self_contained_with_expected_figures_and_numbers() {
    let tmp = TempDir::new().unwrap();
    let (html, r, _) = puma(&tmp);
    // Self-contained: the only URL is the SVG namespace, no scripts or external resources.
    let stripped = html.replace(SVG_NS, "");
    let lower = stripped.to_ascii_lowercase();
    for bad in ["http://", "https://", "<script", "<link", "<img", "<iframe", "@import", "url("] {
        assert!(!lower.contains(bad), "report.html contains `{bad}`");
    }
    assert_eq!(html.matches("<svg").count(), PUMA_SVGS, "SVG figures");
    assert_eq!(html.matches("</svg>").count(), PUMA_SVGS, "closed SVG figures");
    assert_eq!(html.matches(SVG_NS).count(), PUMA_SVGS, "SVG namespaces");
    assert_eq!(html.matches("<figcaption>").count(), PUMA_FIGURES, "captions");
    for k in 1..=PUMA_FIGURES {
        assert!(html.contains(&format!("<b>Figure {k}.</b>")), "figure {k}");
    }
    // Ids are unique and the table of contents points at existing sections.
    let all = ids(&html);
    let unique: HashSet<&String> = all.iter().collect();
    assert_eq!(unique.len(), all.len(), "duplicate ids in {all:?}");
    let toc: Vec<&str> = html.split("href=\"#").skip(1).filter_map(|s| s.split('"').next()).collect();
    assert!(toc.len() >= 8, "table of contents: {toc:?}");
    for t in toc {
        assert!(unique.contains(&t.to_string()), "contents link #{t} has no target");
    }
    // Key numbers, formatted as in the report, from result.json.
    assert_eq!(text_of_id(&html, "converged").as_deref(), Some("converged"));
    let iterations = r["iterations"].as_u64().unwrap().to_string();
    assert_eq!(text_of_id(&html, "iterations").as_deref(), Some(iterations.as_str()));
    for (set, key) in [
        ("calibration", "rms_after"),
        ("calibration", "rms_before"),
        ("validation", "rms_after"),
        ("validation", "max_after"),
    ] {
        let id = format!("{set}-{}", key.replace('_', "-"));
        assert_eq!(text_of_id(&html, &id), Some(mm(num(&r, &[set, key]))), "#{id}");
    }
    let unid = r["unidentifiable"].as_array().unwrap().len().to_string();
    assert_eq!(text_of_id(&html, "unidentifiable-count").as_deref(), Some(unid.as_str()));
    assert_eq!(
        text_of_id(&html, "variance-factor"),
        Some(format!("{:.4}", num(&r, &["variance_factor"])))
    );
    // Correlations: the heat map names every identified parameter, with a colour bar.
    let identified: Vec<&str> = r["parameters"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|p| p["status"] == "identified")
        .map(|p| p["name"].as_str().unwrap())
        .collect();
    let heat = &html[html.find("id=\"fig-correlation\"").expect("heat map figure")..];
    let heat = &heat[..heat.find("</svg>").unwrap()];
    assert_eq!(
        heat.matches("<title>").count(),
        identified.len() * identified.len(),
        "one tooltip per cell"
    );
    for name in &identified {
        assert!(heat.contains(&format!(">{name}</text>")), "heat map label {name}");
    }
    assert!(
        heat.contains(">ρ</text>") && heat.contains(">-1</text>") && heat.contains(">1</text>"),
        "colour bar"
    );
    assert!(html.contains("id=\"strong-correlations\""));
    // The example's wrist parameters are known to be strongly correlated.
    let strong = text_of_id(&html, "strong-correlations").unwrap();
    assert!(strong.contains("alpha5") && strong.contains("d5"), "strong pairs: {strong}");
    // The other new figures.
    for id in ["fig-joint-errors", "fig-residual-qq", "fig-residual-histogram", "fig-selection"] {
        assert!(html.contains(&format!("<figure id=\"{id}\">")), "figure {id}");
    }
    for j in 1..=6 {
        assert!(html.contains(&format!("q{j} (°)\n</text>")), "joint {j} axis");
    }
}

#[test]
fn report_escapes_user_text() {
    let tmp = TempDir::new().unwrap();
    let ex = repo_root().join("examples/puma560");
    for f in ["calibration.csv", "validation.csv"] {
        std::fs::copy(ex.join(f), tmp.path().join(f)).unwrap();
    }
    let text = std::fs::read_to_string(ex.join("setup.toml")).unwrap();
    assert!(text.contains("name = \"puma560\""));
    let text = text.replace("name = \"puma560\"", "name = \"puma <b>560</b> & 'co' \\\"x\\\"\"");
    let setup = tmp.path().join("setup.toml");
    std::fs::write(&setup, text).unwrap();
    let (html, _, _) = calibrate(&setup, tmp.path());
    assert!(!html.contains("<b>560</b>"), "raw user markup in the report");
    assert!(
        html.contains("puma &lt;b&gt;560&lt;/b&gt; &amp; &#39;co&#39; &quot;x&quot;"),
        "escaped name missing"
    );
}

// ---------------------------------------------------------------------------------------
// Headless Chromium
// ---------------------------------------------------------------------------------------

fn chromium() -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("LOOPCAL_CHROMIUM") {
        return Some(p.into());
    }
    let fixed = Path::new("/usr/bin/chromium");
    if fixed.is_file() {
        return Some(fixed.to_path_buf());
    }
    let path = std::env::var_os("PATH")?;
    std::env::split_paths(&path)
        .flat_map(|d| [d.join("chromium"), d.join("chromium-browser")])
        .find(|p| p.is_file())
}

/// Runs Chromium headless on `url` with `extra` arguments, stdout to `stdout`; kills its
/// process group after `secs` seconds.
fn run_chromium(exe: &Path, work: &Path, extra: &[String], url: &str, stdout: &Path, secs: u64) -> ExitStatus {
    let profile = work.join("profile");
    let mut cmd = Command::new(exe);
    cmd.args([
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
    ])
    .arg(format!("--user-data-dir={}", profile.display()))
    .args(extra)
    .arg(url)
    .env("HOME", work)
    .stdin(std::process::Stdio::null())
    .stdout(File::create(stdout).unwrap())
    .stderr(File::create(work.join("chromium-stderr.txt")).unwrap());
    #[cfg(unix)]
    std::os::unix::process::CommandExt::process_group(&mut cmd, 0);
    let mut child = cmd.spawn().expect("start chromium");
    let deadline = Instant::now() + Duration::from_secs(secs);
    loop {
        if let Some(status) = child.try_wait().expect("wait for chromium") {
            return status;
        }
        if Instant::now() > deadline {
            // Only the process group this test started.
            let _ = Command::new("kill").args(["-KILL", "--", &format!("-{}", child.id())]).status();
            let _ = child.kill();
            let _ = child.wait();
            panic!(
                "chromium did not finish within {secs} s; stderr:\n{}",
                std::fs::read_to_string(work.join("chromium-stderr.txt")).unwrap_or_default()
            );
        }
        std::thread::sleep(Duration::from_millis(100));
    }
}

#[test]
fn report_renders_in_headless_chromium() {
    let Some(exe) = chromium() else {
        assert!(
            std::env::var("CI").as_deref() != Ok("true"),
            "chromium is not installed, and under CI (CI=true) the report-render test must run: .ci/run installs it"
        );
        // Straight to the process's stderr, so that it shows without --nocapture.
        let _ = writeln!(std::io::stderr(), "SKIPPED: chromium not installed");
        return;
    };
    let tmp = TempDir::new().unwrap();
    let (_, r, report) = puma(&tmp);
    let report = report.canonicalize().unwrap();
    let url = format!("file://{}", report.display().to_string().replace(' ', "%20"));
    let work = tmp.path().join("chromium");
    std::fs::create_dir_all(&work).unwrap();
    let chromium_log = || std::fs::read_to_string(work.join("chromium-stderr.txt")).unwrap_or_default();

    // The DOM, as parsed by the browser.
    let dom_path = work.join("dom.html");
    let st = run_chromium(&exe, &work, &["--dump-dom".into()], &url, &dom_path, 120);
    assert!(st.success(), "chromium --dump-dom failed ({st}):\n{}", chromium_log());
    let dom = std::fs::read_to_string(&dom_path).unwrap();
    assert_eq!(dom.matches("<svg").count(), PUMA_SVGS, "SVG elements in the DOM");
    assert_eq!(dom.matches("<figcaption").count(), PUMA_FIGURES, "figures in the DOM");
    assert_eq!(text_of_id(&dom, "converged").as_deref(), Some("converged"), "DOM #converged");
    for set in ["calibration", "validation"] {
        let want = mm(num(&r, &[set, "rms_after"]));
        let id = format!("{set}-rms-after");
        assert_eq!(text_of_id(&dom, &id).as_deref(), Some(want.as_str()), "DOM #{id}");
    }

    // The screenshot.
    let shot = work.join("shot.png");
    let args = [format!("--screenshot={}", shot.display()), "--window-size=1200,3000".into()];
    let st = run_chromium(&exe, &work, &args, &url, &work.join("shot-stdout.txt"), 120);
    assert!(st.success(), "chromium --screenshot failed ({st}):\n{}", chromium_log());
    let bytes = std::fs::read(&shot).expect("screenshot written");
    assert!(bytes.len() > 30_000, "screenshot is only {} bytes: blank?", bytes.len());
    let img = png::decode(&bytes).expect("screenshot decodes");
    let s = img.stats();
    let _ = writeln!(
        std::io::stderr(),
        "screenshot {}x{}: {} bytes, luminance sd {:.1}, non-white {:.1} % ({:.1} % in the lower half), \
{} plot-blue and {} plot-red pixels",
        img.width,
        img.height,
        bytes.len(),
        s.luminance_sd,
        100.0 * s.non_white,
        100.0 * s.non_white_lower,
        s.blue,
        s.red
    );
    assert!(
        img.width >= 1200 && img.height >= 3000,
        "screenshot size {}x{}",
        img.width,
        img.height
    );
    assert!(s.luminance_sd > 15.0, "screenshot is nearly uniform: {s:?}");
    assert!(s.non_white > 0.02, "screenshot is nearly blank: {s:?}");
    assert!(s.non_white_lower > 0.01, "lower half of the screenshot is blank: {s:?}");
    // The plots were drawn: their marker colours are on the page.
    assert!(s.blue > 500 && s.red > 200, "plot colours missing: {s:?}");
}

/// A minimal PNG reader (8-bit grey/RGB/RGBA, not interlaced) with its own inflate, so
/// that the screenshot can be checked without more dependencies.
mod png {
    pub struct Image {
        pub width: usize,
        pub height: usize,
        channels: usize,
        pixels: Vec<u8>,
    }

    #[derive(Debug)]
    pub struct Stats {
        pub luminance_sd: f64,
        pub non_white: f64,
        pub non_white_lower: f64,
        pub blue: usize,
        pub red: usize,
    }

    impl Image {
        fn rgb(&self, i: usize) -> (u8, u8, u8) {
            let p = &self.pixels[i * self.channels..];
            if self.channels >= 3 {
                (p[0], p[1], p[2])
            } else {
                (p[0], p[0], p[0])
            }
        }

        pub fn stats(&self) -> Stats {
            let n = self.width * self.height;
            let (mut sum, mut sum2, mut nw, mut nw_lower, mut blue, mut red) = (0.0, 0.0, 0usize, 0usize, 0, 0);
            let near = |a: (u8, u8, u8), b: (u8, u8, u8)| {
                (a.0 as i32 - b.0 as i32).abs() < 30 && (a.1 as i32 - b.1 as i32).abs() < 30 && (a.2 as i32 - b.2 as i32).abs() < 30
            };
            for i in 0..n {
                let c = self.rgb(i);
                let l = 0.299 * c.0 as f64 + 0.587 * c.1 as f64 + 0.114 * c.2 as f64;
                sum += l;
                sum2 += l * l;
                if l < 240.0 {
                    nw += 1;
                    if i / self.width >= self.height / 2 {
                        nw_lower += 1;
                    }
                }
                blue += near(c, (31, 119, 180)) as usize;
                red += near(c, (214, 39, 40)) as usize;
            }
            let mean = sum / n as f64;
            Stats {
                luminance_sd: (sum2 / n as f64 - mean * mean).max(0.0).sqrt(),
                non_white: nw as f64 / n as f64,
                non_white_lower: nw_lower as f64 / (n - n / 2).max(1) as f64,
                blue,
                red,
            }
        }
    }

    fn be32(b: &[u8]) -> usize {
        u32::from_be_bytes([b[0], b[1], b[2], b[3]]) as usize
    }

    pub fn decode(bytes: &[u8]) -> Result<Image, String> {
        if bytes.len() < 8 || bytes[..8] != [137, 80, 78, 71, 13, 10, 26, 10] {
            return Err("not a PNG".into());
        }
        let (mut pos, mut ihdr, mut idat) = (8, None, Vec::new());
        while pos + 8 <= bytes.len() {
            let len = be32(&bytes[pos..]);
            let kind = &bytes[pos + 4..pos + 8];
            let data = bytes.get(pos + 8..pos + 8 + len).ok_or("truncated chunk")?;
            match kind {
                b"IHDR" => ihdr = Some(data.to_vec()),
                b"IDAT" => idat.extend_from_slice(data),
                b"IEND" => break,
                _ => {}
            }
            pos += 12 + len;
        }
        let h = ihdr.ok_or("no IHDR")?;
        let (width, height, depth, ctype, interlace) = (be32(&h[0..]), be32(&h[4..]), h[8], h[9], h[12]);
        let channels = match ctype {
            0 => 1,
            2 => 3,
            4 => 2,
            6 => 4,
            _ => return Err(format!("colour type {ctype} not supported")),
        };
        if depth != 8 || interlace != 0 {
            return Err(format!("bit depth {depth} / interlace {interlace} not supported"));
        }
        if idat.len() < 2 || idat[0] & 0x0f != 8 || idat[1] & 0x20 != 0 {
            return Err("not a plain zlib stream".into());
        }
        let raw = inflate(&idat[2..])?;
        let stride = width * channels;
        if raw.len() < height * (stride + 1) {
            return Err(format!("{} bytes of image data, need {}", raw.len(), height * (stride + 1)));
        }
        let mut pixels = vec![0u8; height * stride];
        for y in 0..height {
            let filter = raw[y * (stride + 1)];
            let line = &raw[y * (stride + 1) + 1..(y + 1) * (stride + 1)];
            let (done, rest) = pixels.split_at_mut(y * stride);
            let prev = if y > 0 { &done[(y - 1) * stride..] } else { &[][..] };
            let cur = &mut rest[..stride];
            for x in 0..stride {
                let a = if x >= channels { cur[x - channels] } else { 0 };
                let b = prev.get(x).copied().unwrap_or(0);
                let c = if x >= channels {
                    prev.get(x - channels).copied().unwrap_or(0)
                } else {
                    0
                };
                let pred = match filter {
                    0 => 0,
                    1 => a,
                    2 => b,
                    3 => ((a as u16 + b as u16) / 2) as u8,
                    4 => {
                        let p = a as i16 + b as i16 - c as i16;
                        let (pa, pb, pc) = ((p - a as i16).abs(), (p - b as i16).abs(), (p - c as i16).abs());
                        if pa <= pb && pa <= pc {
                            a
                        } else if pb <= pc {
                            b
                        } else {
                            c
                        }
                    }
                    f => return Err(format!("filter {f}")),
                };
                cur[x] = line[x].wrapping_add(pred);
            }
        }
        Ok(Image {
            width,
            height,
            channels,
            pixels,
        })
    }

    struct Bits<'a> {
        data: &'a [u8],
        pos: usize,
        buf: u64,
        count: u32,
    }

    impl Bits<'_> {
        fn get(&mut self, n: u32) -> Result<u32, String> {
            while self.count < n {
                let b = *self.data.get(self.pos).ok_or("deflate stream truncated")?;
                self.pos += 1;
                self.buf |= (b as u64) << self.count;
                self.count += 8;
            }
            let v = (self.buf & ((1u64 << n) - 1)) as u32;
            self.buf >>= n;
            self.count -= n;
            Ok(v)
        }
    }

    /// Canonical Huffman code: codes per length and symbols in code order.
    struct Huffman {
        counts: [u16; 16],
        symbols: Vec<u16>,
    }

    impl Huffman {
        fn new(lengths: &[u8]) -> Self {
            let mut counts = [0u16; 16];
            for &l in lengths {
                counts[l as usize] += 1;
            }
            counts[0] = 0;
            let mut offs = [0usize; 16];
            for l in 1..16 {
                offs[l] = offs[l - 1] + counts[l - 1] as usize;
            }
            let mut symbols = vec![0u16; lengths.len()];
            for (s, &l) in lengths.iter().enumerate() {
                if l != 0 {
                    symbols[offs[l as usize]] = s as u16;
                    offs[l as usize] += 1;
                }
            }
            Huffman { counts, symbols }
        }

        fn decode(&self, bits: &mut Bits) -> Result<u16, String> {
            let (mut code, mut first, mut index) = (0i32, 0i32, 0i32);
            for len in 1..16 {
                code |= bits.get(1)? as i32;
                let count = self.counts[len] as i32;
                if code - first < count {
                    return Ok(self.symbols[(index + code - first) as usize]);
                }
                index += count;
                first = (first + count) << 1;
                code <<= 1;
            }
            Err("bad Huffman code".into())
        }
    }

    const LBASE: [u16; 29] = [
        3, 4, 5, 6, 7, 8, 9, 10, 11, 13, 15, 17, 19, 23, 27, 31, 35, 43, 51, 59, 67, 83, 99, 115, 131, 163, 195, 227, 258,
    ];
    const LEXT: [u8; 29] = [
        0, 0, 0, 0, 0, 0, 0, 0, 1, 1, 1, 1, 2, 2, 2, 2, 3, 3, 3, 3, 4, 4, 4, 4, 5, 5, 5, 5, 0,
    ];
    const DBASE: [u16; 30] = [
        1, 2, 3, 4, 5, 7, 9, 13, 17, 25, 33, 49, 65, 97, 129, 193, 257, 385, 513, 769, 1025, 1537, 2049, 3073, 4097, 6145, 8193, 12289,
        16385, 24577,
    ];
    const DEXT: [u8; 30] = [
        0, 0, 0, 0, 1, 1, 2, 2, 3, 3, 4, 4, 5, 5, 6, 6, 7, 7, 8, 8, 9, 9, 10, 10, 11, 11, 12, 12, 13, 13,
    ];
    const ORDER: [usize; 19] = [16, 17, 18, 0, 8, 7, 9, 6, 10, 5, 11, 4, 12, 3, 13, 2, 14, 1, 15];

    /// Raw DEFLATE (RFC 1951).
    pub fn inflate(data: &[u8]) -> Result<Vec<u8>, String> {
        let mut bits = Bits {
            data,
            pos: 0,
            buf: 0,
            count: 0,
        };
        let mut out = Vec::new();
        loop {
            let last = bits.get(1)?;
            match bits.get(2)? {
                0 => {
                    // Stored: skip to the byte boundary (the buffer holds under a byte).
                    bits.buf = 0;
                    bits.count = 0;
                    let p = bits.pos;
                    let h = data.get(p..p + 4).ok_or("stored block truncated")?;
                    let len = u16::from_le_bytes([h[0], h[1]]) as usize;
                    out.extend_from_slice(data.get(p + 4..p + 4 + len).ok_or("stored block truncated")?);
                    bits.pos = p + 4 + len;
                }
                1 => {
                    let mut l = [8u8; 288];
                    l[144..256].fill(9);
                    l[256..280].fill(7);
                    codes(&mut bits, &mut out, &Huffman::new(&l), &Huffman::new(&[5u8; 30]))?;
                }
                2 => {
                    let nlen = bits.get(5)? as usize + 257;
                    let ndist = bits.get(5)? as usize + 1;
                    let ncode = bits.get(4)? as usize + 4;
                    let mut cl = [0u8; 19];
                    for &k in ORDER.iter().take(ncode) {
                        cl[k] = bits.get(3)? as u8;
                    }
                    let clh = Huffman::new(&cl);
                    let mut lens = vec![0u8; nlen + ndist];
                    let mut i = 0;
                    while i < lens.len() {
                        let sym = clh.decode(&mut bits)?;
                        let (v, rep) = match sym {
                            0..=15 => (sym as u8, 1),
                            16 => (
                                *lens.get(i.wrapping_sub(1)).ok_or("repeat with no length")?,
                                3 + bits.get(2)? as usize,
                            ),
                            17 => (0, 3 + bits.get(3)? as usize),
                            _ => (0, 11 + bits.get(7)? as usize),
                        };
                        if i + rep > lens.len() {
                            return Err("too many code lengths".into());
                        }
                        lens[i..i + rep].fill(v);
                        i += rep;
                    }
                    codes(&mut bits, &mut out, &Huffman::new(&lens[..nlen]), &Huffman::new(&lens[nlen..]))?;
                }
                _ => return Err("bad block type".into()),
            }
            if last == 1 {
                return Ok(out);
            }
        }
    }

    fn codes(bits: &mut Bits, out: &mut Vec<u8>, lit: &Huffman, dist: &Huffman) -> Result<(), String> {
        loop {
            let sym = lit.decode(bits)? as usize;
            match sym {
                0..=255 => out.push(sym as u8),
                256 => return Ok(()),
                _ => {
                    let s = sym - 257;
                    if s >= 29 {
                        return Err("bad length symbol".into());
                    }
                    let len = LBASE[s] as usize + bits.get(LEXT[s] as u32)? as usize;
                    let d = dist.decode(bits)? as usize;
                    if d >= 30 {
                        return Err("bad distance symbol".into());
                    }
                    let back = DBASE[d] as usize + bits.get(DEXT[d] as u32)? as usize;
                    if back > out.len() {
                        return Err("distance too far back".into());
                    }
                    let start = out.len() - back;
                    for k in 0..len {
                        out.push(out[start + k]);
                    }
                }
            }
        }
    }
}

/// At 20,000 poses the plots draw a bounded, deterministic selection of the poses (every
/// k-th and the largest errors) and say so in their captions; errors.csv keeps every pose.
#[test]
fn large_campaign_report_is_decimated_and_says_so() {
    let tmp = TempDir::new().unwrap();
    let sim = tmp.path().join("sim");
    let o = Command::new(env!("CARGO_BIN_EXE_loopcal"))
        .args(["simulate", "--poses", "20000", "--seed", "5", "--out"])
        .arg(&sim)
        .arg(repo_root().join("examples/puma560/nominal.toml"))
        .output()
        .expect("run loopcal");
    assert_eq!(o.status.code(), Some(0), "simulate: {}", String::from_utf8_lossy(&o.stderr));
    let (html, _, path) = calibrate(&sim.join("setup.toml"), tmp.path());
    // Undecimated, this report was 3.5 MB.
    let size = std::fs::metadata(&path).unwrap().len();
    assert!(size < 1_500_000, "report.html is {size} bytes");
    let figure = |id: &str| {
        let at = html.find(&format!("<figure id=\"{id}\">")).unwrap_or_else(|| panic!("figure {id}"));
        let f = &html[at..];
        f[..f.find("</figure>").unwrap()].to_string()
    };
    for (id, note, most) in [
        ("fig-errors-calibration", "of the 20000 poses is drawn, with the", 2 * 1200),
        ("fig-errors-validation", "of the 10000 poses is drawn, with the", 2 * 1200),
        ("fig-outliers", "of the 20000 poses is drawn, with the", 1200),
        ("fig-joint-errors", "of the 20000 calibration poses is drawn", 6 * 2 * 300),
        ("fig-residual-qq", "of the 60000 order statistics is drawn", 1500),
    ] {
        let f = figure(id);
        let caption = &f[f.find("<figcaption>").unwrap()..];
        assert!(caption.contains("For size, every ") && caption.contains(note), "{id}: {caption}");
        // Legend markers aside.
        let circles = f.matches("<circle").count();
        assert!(circles <= most + 2, "{id} draws {circles} points");
    }
    let errors = std::fs::read_to_string(tmp.path().join("out/errors.csv")).unwrap();
    assert_eq!(errors.lines().count(), 1 + 20000 + 10000, "errors.csv keeps every pose");
}

/// The bundled example is small enough to be drawn whole.
#[test]
fn small_campaign_report_draws_every_pose() {
    let tmp = TempDir::new().unwrap();
    let (html, _, _) = puma(&tmp);
    assert!(!html.contains("For size"), "the example's plots were decimated");
}
