//! Every character the app shows has a glyph in its fonts: egui draws a box for the others.
//!
//! Two checks, one per way text reaches the screen:
//! - every string and character literal in the app's UI sources (labels, buttons, hints and
//!   hover texts, messages, including those only shown on hover or on error), laid out with the
//!   app's fonts;
//! - every piece of text in the frames the app paints with an episode and its dataset open
//!   (which adds what is built at run time: file names, numbers, units, tables).

use std::sync::Arc;

use super::{AppArgs, Settings, Workstation};

/// The sources whose literals reach the UI.
const SOURCES: &[(&str, &str)] = &[
    ("gui/mod.rs", include_str!("mod.rs")),
    ("gui/browser.rs", include_str!("browser.rs")),
    ("gui/camera.rs", include_str!("camera.rs")),
    ("gui/jobs.rs", include_str!("jobs.rs")),
    ("gui/panels.rs", include_str!("panels.rs")),
    ("gui/runner.rs", include_str!("runner.rs")),
    ("gui/verification.rs", include_str!("verification.rs")),
    ("gui/view3d.rs", include_str!("view3d.rs")),
    ("playback.rs", include_str!("../playback.rs")),
    ("scene3d.rs", include_str!("../scene3d.rs")),
];

/// The string and character literals of Rust source `text`, with their line numbers and escapes
/// decoded (`\n`, `\u{25b8}`, …); comments are skipped.
fn literals(text: &str) -> Vec<(usize, String)> {
    let chars: Vec<char> = text.chars().collect();
    let mut out = Vec::new();
    let (mut i, mut line) = (0, 1);
    let at = |i: usize| chars.get(i).copied().unwrap_or('\0');
    while i < chars.len() {
        let c = chars[i];
        if c == '\n' {
            line += 1;
            i += 1;
        } else if c == '/' && at(i + 1) == '/' {
            while i < chars.len() && chars[i] != '\n' {
                i += 1;
            }
        } else if c == '/' && at(i + 1) == '*' {
            i += 2;
            while i < chars.len() && !(chars[i] == '*' && at(i + 1) == '/') {
                line += usize::from(chars[i] == '\n');
                i += 1;
            }
            i += 2;
        } else if c == 'r' && (at(i + 1) == '"' || (at(i + 1) == '#' && !at(i.wrapping_sub(1)).is_alphanumeric())) {
            // Raw string r"…" / r#"…"#.
            let mut j = i + 1;
            let mut hashes = 0;
            while at(j) == '#' {
                hashes += 1;
                j += 1;
            }
            if at(j) != '"' {
                i += 1;
                continue;
            }
            let start_line = line;
            let mut value = String::new();
            j += 1;
            while j < chars.len() {
                if chars[j] == '"' && (1..=hashes).all(|k| at(j + k) == '#') {
                    break;
                }
                line += usize::from(chars[j] == '\n');
                value.push(chars[j]);
                j += 1;
            }
            out.push((start_line, value));
            i = j + 1 + hashes;
        } else if c == '"' {
            let start_line = line;
            let mut value = String::new();
            let mut j = i + 1;
            while j < chars.len() && chars[j] != '"' {
                if chars[j] == '\\' {
                    let (decoded, used) = escape(&chars[j..]);
                    value.extend(decoded);
                    line += chars[j..j + used].iter().filter(|&&c| c == '\n').count();
                    j += used;
                } else {
                    line += usize::from(chars[j] == '\n');
                    value.push(chars[j]);
                    j += 1;
                }
            }
            out.push((start_line, value));
            i = j + 1;
        } else if c == '\'' {
            // A character literal ('x', '\n', '\u{…}'), or else a lifetime.
            if at(i + 1) == '\\' {
                let (decoded, used) = escape(&chars[i + 1..]);
                if at(i + 1 + used) == '\'' {
                    out.push((line, decoded.into_iter().collect()));
                    i += used + 2;
                    continue;
                }
            } else if at(i + 2) == '\'' && at(i + 1) != '\n' {
                out.push((line, at(i + 1).to_string()));
                i += 3;
                continue;
            }
            i += 1;
        } else if c.is_alphanumeric() || c == '_' {
            // Identifiers (so the `r` of `for` or `br` never starts a raw string).
            while i < chars.len() && (chars[i].is_alphanumeric() || chars[i] == '_') {
                i += 1;
            }
        } else {
            i += 1;
        }
    }
    out
}

/// Decodes the escape at the start of `rest` (which begins with `\`): the characters it stands
/// for and how many source characters it used.
fn escape(rest: &[char]) -> (Option<char>, usize) {
    match rest.get(1) {
        Some('n') => (Some('\n'), 2),
        Some('t') => (Some('\t'), 2),
        Some('r') => (Some('\r'), 2),
        Some('0') => (Some('\0'), 2),
        Some('u') => {
            let end = rest.iter().position(|&c| c == '}').unwrap_or(rest.len() - 1);
            let hex: String = rest.get(3..end).unwrap_or_default().iter().collect();
            (u32::from_str_radix(&hex, 16).ok().and_then(char::from_u32), end + 1)
        }
        Some('x') => {
            let hex: String = rest.get(2..4).unwrap_or_default().iter().collect();
            (u32::from_str_radix(&hex, 16).ok().and_then(char::from_u32), 4)
        }
        // A line continuation: the newline and the next line's indentation are dropped.
        Some('\n') => {
            let skip = rest[2..].iter().take_while(|c| c.is_whitespace()).count();
            (None, 2 + skip)
        }
        Some(&c) => (Some(c), 2),
        None => (None, 1),
    }
}

/// The characters of `text` that `font` has no glyph for (control characters aside).
fn missing(ctx: &egui::Context, font: &egui::FontId, text: &str) -> Vec<char> {
    ctx.fonts_mut(|fonts| {
        text.chars()
            .filter(|c| !c.is_control() && !fonts.has_glyph(font, *c))
            .collect()
    })
}

/// A context with the app's fonts loaded (they load on the first frame).
fn context() -> egui::Context {
    let ctx = egui::Context::default();
    let mut output = ctx.run_ui(egui::RawInput::default(), |_| {});
    // No renderer takes the font atlas here: the deltas are dropped on purpose.
    output.textures_delta.clear();
    ctx
}

#[test]
fn the_literal_scanner_finds_strings_chars_and_escapes() {
    let source = "// a comment \"not a literal\"\nlet a = \"File ▸ Open\"; /* \"no\" */\nlet b = '→'; fn f<'a>(x: &'a str) {}\nlet c = r#\"raw \"q\"\"#; let d = \"\\u{25b8} \\\"x\\\"\";";
    let found = literals(source);
    let texts: Vec<&str> = found.iter().map(|(_, t)| t.as_str()).collect();
    assert_eq!(texts, ["File ▸ Open", "→", "raw \"q\"", "▸ \"x\""], "{found:?}");
    assert_eq!(found[0].0, 2);
    assert_eq!(found[1].0, 3);
}

#[test]
fn the_check_sees_a_missing_glyph() {
    // The glyph of the first-run report: the default fonts have no U+25B8, so the check must
    // catch it (otherwise the tests below could not fail).
    let ctx = context();
    assert_eq!(missing(&ctx, &egui::FontId::proportional(14.0), "File ▸ Open"), ['▸']);
    assert!(missing(&ctx, &egui::FontId::proportional(14.0), "File > Open").is_empty());
}

#[test]
fn every_literal_of_the_ui_has_a_glyph() {
    let ctx = context();
    let fonts = [egui::FontId::proportional(14.0), egui::FontId::monospace(14.0)];
    let mut bad = Vec::new();
    let mut checked = 0;
    for (file, source) in SOURCES {
        for (line, text) in literals(source) {
            checked += 1;
            for font in &fonts {
                let lacking = missing(&ctx, font, &text);
                if !lacking.is_empty() {
                    bad.push(format!("{file}:{line}: {lacking:?} ({:?}) in {text:?}", font.family));
                }
            }
        }
    }
    assert!(checked > 300, "only {checked} literals found: is the scanner broken?");
    assert!(
        bad.is_empty(),
        "characters without a glyph (drawn as boxes):\n{}",
        bad.join("\n")
    );
}

/// Every text shape in `shapes`, nested ones included.
fn texts(shapes: &[egui::epaint::ClippedShape]) -> Vec<Arc<egui::text::Galley>> {
    fn walk(shape: &egui::Shape, out: &mut Vec<Arc<egui::text::Galley>>) {
        match shape {
            egui::Shape::Text(text) => out.push(text.galley.clone()),
            egui::Shape::Vec(shapes) => shapes.iter().for_each(|s| walk(s, out)),
            _ => {}
        }
    }
    let mut out = Vec::new();
    for clipped in shapes {
        walk(&clipped.shape, &mut out);
    }
    out
}

#[test]
fn every_painted_text_has_a_glyph() {
    use p2pt_engine::sim::collect::{CollectConfig, RecordOptions, collect};
    use p2pt_engine::sim::world::default_cameras;
    use p2pt_engine::sim::{SimAssets, SimConfig, TaskKind, Thresholds};

    let dir = tempfile::tempdir().unwrap();
    let config = CollectConfig {
        task: TaskKind::Knife,
        episodes: 1,
        seed: 0,
        sim: SimConfig {
            cameras: default_cameras(64, 48),
            ..SimConfig::default()
        },
        thresholds: Thresholds::shipped().unwrap(),
        record: RecordOptions::default(),
        keep_failures: true,
    };
    let assets = SimAssets::load().unwrap();
    let report = collect(&assets, &config, dir.path(), &p2pt_engine::progress::NoProgress).unwrap();
    let episode = report.files.first().expect("one episode").clone();

    let ctx = context();
    let args = AppArgs {
        open: vec![dir.path().to_owned(), episode],
        play: false,
        frames: None,
        screenshot: None,
        size: "1600x900".into(),
        collect: None,
        teleop: None,
        watch: None,
        watch_task: "hammer".into(),
    };
    let mut app = Workstation::with_settings(&ctx, Settings::default(), false, args, Arc::default());
    let input = || egui::RawInput {
        screen_rect: Some(egui::Rect::from_min_size(egui::Pos2::ZERO, egui::vec2(1600.0, 900.0))),
        ..Default::default()
    };
    // Frames until both the episode and the folder are open (they load on workers).
    let started = std::time::Instant::now();
    while (app.episode.is_none() || app.dataset.is_none()) && started.elapsed().as_secs() < 60 {
        let mut output = ctx.run_ui(input(), |ui| app.frame_ui(ui));
        output.textures_delta.clear();
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    assert!(
        app.episode.is_some() && app.dataset.is_some(),
        "the episode and its folder did not open"
    );
    let mut bad = Vec::new();
    let mut painted = 0;
    for tab in [
        super::PlotTab::Pose,
        super::PlotTab::Quality,
        super::PlotTab::Joints,
        super::PlotTab::Actions,
    ] {
        app.plot_tab = tab;
        app.time = 1.0;
        let mut output = ctx.run_ui(input(), |ui| app.frame_ui(ui));
        output.textures_delta.clear();
        for galley in texts(&output.shapes) {
            for section in &galley.job.sections {
                let range = section.byte_range.start.0..section.byte_range.end.0;
                let text = galley.job.text.get(range).unwrap_or_default();
                painted += text.len();
                let lacking = missing(&ctx, &section.format.font_id, text);
                if !lacking.is_empty() {
                    bad.push(format!("{lacking:?} in {text:?}"));
                }
            }
        }
    }
    assert!(
        painted > 500,
        "only {painted} bytes of text painted: did the app draw its panels?"
    );
    bad.sort();
    bad.dedup();
    assert!(
        bad.is_empty(),
        "painted characters without a glyph:\n{}",
        bad.join("\n")
    );
}
