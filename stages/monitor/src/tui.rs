//! The terminal view (ratatui): a row per stage, the latest classification, a timeline.

use crate::state::State;
use anyhow::Result;
use crossterm::event::{self, Event, KeyCode, KeyModifiers};
use ratatui::DefaultTerminal;
use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::style::{Color, Modifier, Style};
use ratatui::text::{Line, Span};
use ratatui::widgets::{Block, Borders, Cell, Gauge, Paragraph, Row, Table};
use std::time::Duration;

/// A grey TBR image as terminal cells: each cell is two pixels stacked (`▀`, upper pixel in
/// the foreground colour, lower in the background), coloured with Jet. Each pixel shows the
/// maximum of the block it covers, so sparse events stay visible when scaled down.
pub fn picture(pixels: &[u8], w: usize, h: usize, cols: usize, rows: usize) -> Vec<Line<'static>> {
    if w == 0 || h == 0 || cols == 0 || rows == 0 || pixels.len() < w * h {
        return vec![];
    }
    // Keep the aspect ratio: a cell is about twice as high as wide, i.e. two pixels.
    let scale = (w as f64 / cols as f64).max(h as f64 / (2 * rows) as f64);
    let (pw, ph) = (
        ((w as f64 / scale) as usize).max(1),
        ((h as f64 / scale) as usize).max(1),
    );
    let lut = evgest_frames::colormap::JET_RGB;
    let sample = |px: usize, py: usize| -> Color {
        let (x0, x1) = (
            (px as f64 * scale) as usize,
            (((px + 1) as f64 * scale) as usize).min(w).max(1),
        );
        let (y0, y1) = (
            (py as f64 * scale) as usize,
            (((py + 1) as f64 * scale) as usize).min(h).max(1),
        );
        let mut v = 0u8;
        for y in y0.min(h - 1)..y1.max(y0 + 1).min(h) {
            for x in x0.min(w - 1)..x1.max(x0 + 1).min(w) {
                v = v.max(pixels[y * w + x]);
            }
        }
        let [r, g, b] = lut[v as usize];
        Color::Rgb(r, g, b)
    };
    (0..ph.div_ceil(2))
        .map(|row| {
            let spans: Vec<Span> = (0..pw)
                .map(|px| {
                    let top = sample(px, 2 * row);
                    let bottom = if 2 * row + 1 < ph {
                        sample(px, 2 * row + 1)
                    } else {
                        Color::Reset
                    };
                    Span::styled("▀", Style::default().fg(top).bg(bottom))
                })
                .collect();
            Line::from(spans)
        })
        .collect()
}

pub struct Tui {
    terminal: DefaultTerminal,
}

const PALETTE: [Color; 6] = [
    Color::Blue,
    Color::Green,
    Color::Yellow,
    Color::Magenta,
    Color::Cyan,
    Color::Red,
];

fn colour_of(label: &str, names: &[String]) -> Color {
    let i = names.iter().position(|n| n == label).unwrap_or(0);
    PALETTE[i % PALETTE.len()]
}

impl Tui {
    pub fn start() -> Result<Tui> {
        Ok(Tui {
            terminal: ratatui::init(),
        })
    }

    pub fn stop(self) -> Result<()> {
        ratatui::restore();
        Ok(())
    }

    /// Draws one frame; returns true when the user asked to quit (q, Esc, Ctrl-C).
    pub fn draw(&mut self, state: &State) -> Result<bool> {
        self.terminal.draw(|f| render(f, state))?;
        while event::poll(Duration::ZERO)? {
            if let Event::Key(k) = event::read()? {
                let ctrl_c =
                    k.code == KeyCode::Char('c') && k.modifiers.contains(KeyModifiers::CONTROL);
                if ctrl_c || matches!(k.code, KeyCode::Char('q') | KeyCode::Esc) {
                    return Ok(true);
                }
            }
        }
        Ok(false)
    }
}

/// The picture's width beside the rest, which keeps at least [`LEFT_MIN`] columns: full
/// (62) on a wide terminal, narrower down to [`PICTURE_MIN`], and none below that (at
/// 80 columns, a laptop terminal's first size, the stages and classification need them).
const PICTURE_FULL: u16 = 62;
const PICTURE_MIN: u16 = 24;
const LEFT_MIN: u16 = 72;

fn picture_width(total: u16) -> u16 {
    let room = total.saturating_sub(LEFT_MIN);
    if room >= PICTURE_MIN {
        room.min(PICTURE_FULL)
    } else {
        0
    }
}

/// As many whole `entries` as fit in `width` columns, two spaces apart, and `…` when some
/// were left out: a step's name is never cut in the middle.
fn whole_entries(entries: &[String], width: usize) -> String {
    let mut out = String::new();
    for (i, e) in entries.iter().enumerate() {
        let sep = if out.is_empty() { 0 } else { 2 };
        let more = i + 1 < entries.len();
        let need = out.chars().count() + sep + e.chars().count() + if more { 2 } else { 0 };
        if need > width {
            if width > 0 {
                out.push_str(if out.is_empty() { "…" } else { " …" });
            }
            return out;
        }
        if sep > 0 {
            out.push_str("  ");
        }
        out.push_str(e);
    }
    out
}

/// How wide the stage table's name column is and whether the step timings fit beside
/// the numbers (in a column of their own when at least [`STEPS_INLINE`] columns are left
/// for them) or go on a line below each stage.
struct StageLayout {
    name_width: usize,
    inner_width: usize,
    steps_inline: bool,
}

impl StageLayout {
    fn of(state: &State, width: u16) -> StageLayout {
        let name_width = state
            .stages
            .values()
            .map(|s| stage_name(s).chars().count())
            .chain([5])
            .max()
            .map_or(5, |w| w.min(32));
        let inner_width = (width as usize).saturating_sub(2);
        let fixed = name_width + FIXED_COLUMNS + COLUMNS.len();
        StageLayout {
            name_width,
            inner_width,
            steps_inline: inner_width.saturating_sub(fixed) >= STEPS_INLINE,
        }
    }

    /// Lines of the table a stage takes.
    fn per_stage(&self) -> u16 {
        if self.steps_inline { 1 } else { 2 }
    }
}

/// A stage's name in the table: its kind and its instance (the model, the input).
fn stage_name(s: &evgest_wire::StageStats) -> String {
    format!("{} {}", s.stage.name(), s.instance.as_str())
}

/// The class names of the newest classification, in its order.
fn class_names(state: &State) -> Vec<String> {
    state
        .latest
        .map(|c| {
            (0..c.n_classes as usize)
                .map(|i| c.class_names[i].as_str().to_string())
                .collect()
        })
        .unwrap_or_default()
}

/// The whole view into `f`'s area: the stage table on top, the classification and its
/// timeline below with the TBR frame beside them (when there is room), the keys last.
fn render(f: &mut ratatui::Frame, state: &State) {
    let names = class_names(state);
    let n_classes = names.len().max(1) as u16;
    let layout = StageLayout::of(state, f.area().width);
    let [stages_area, middle, help] = Layout::vertical([
        Constraint::Length(state.stages.len() as u16 * layout.per_stage() + 3),
        Constraint::Min(n_classes + 5),
        Constraint::Length(1),
    ])
    .areas(f.area());
    let [left, picture_area] = Layout::horizontal([
        Constraint::Min(0),
        Constraint::Length(picture_width(middle.width)),
    ])
    .areas(middle);
    let [class_area, timeline_area, _] = Layout::vertical([
        Constraint::Length(n_classes + 2),
        Constraint::Length(3),
        Constraint::Min(0),
    ])
    .areas(left);
    render_picture(f, state, picture_area);
    render_stages(f, state, &layout, stages_area);
    render_classification(f, state, &names, class_area);
    render_timeline(f, state, &names, timeline_area);
    f.render_widget(Paragraph::new(" q / Esc / Ctrl-C: quit"), help);
}

/// The newest TBR frame in half-block characters, titled with its index and size.
fn render_picture(f: &mut ratatui::Frame, state: &State, area: Rect) {
    let title = match &state.picture {
        Some((w, h, _, i)) => format!(" TBR frame {i} ({w}×{h}) "),
        None => " TBR frame: waiting ".to_string(),
    };
    let block = Block::default().borders(Borders::ALL).title(title);
    let inner = block.inner(area);
    if area.width > 0 {
        f.render_widget(block, area);
    }
    if let Some((w, h, pixels, _)) = state.picture.as_ref().filter(|_| inner.width > 0) {
        f.render_widget(
            Paragraph::new(picture(
                pixels,
                *w as usize,
                *h as usize,
                inner.width as usize,
                inner.height as usize,
            )),
            inner,
        );
    }
}

/// The headers of the stage table after the stage's name.
const HEADER: [&str; 7] = [
    "pid",
    "in/s",
    "out/s",
    "backlog",
    "lag ms",
    "drops",
    "steps p50/p99",
];

/// The stage table: a stage per row (the bottleneck in red), its rates, backlog, lag and
/// drops, and its step timings as whole entries.
fn render_stages(f: &mut ratatui::Frame, state: &State, layout: &StageLayout, area: Rect) {
    let bottleneck = state.bottleneck();
    let block = Block::default()
        .borders(Borders::ALL)
        .title(" evgest: stages (red = saturating) ");
    let bold = Style::default().add_modifier(Modifier::BOLD);
    let fields = |s: &evgest_wire::StageStats| {
        [
            s.pid.to_string(),
            format!("{:.0}", s.rate_in),
            format!("{:.0}", s.rate_out),
            s.backlog.to_string(),
            format!("{:.1}", s.lag_us as f64 / 1e3),
            evgest_pipeline::report::total_drops(s).to_string(),
        ]
    };
    let steps_of = |s: &evgest_wire::StageStats| -> Vec<String> {
        s.timings()
            .iter()
            .filter(|t| t.count > 0)
            .map(|t| format!("{} {:.0}/{:.0}µs", t.name.as_str(), t.p50_us, t.p99_us))
            .collect()
    };
    let style_of = |key: &(u32, u32)| {
        if Some(*key) == bottleneck {
            Style::default().fg(Color::Red).add_modifier(Modifier::BOLD)
        } else {
            Style::default()
        }
    };
    let (name_width, inner_width) = (layout.name_width, layout.inner_width);
    if layout.steps_inline {
        let steps_width = inner_width - (name_width + FIXED_COLUMNS + COLUMNS.len());
        let rows = state.stages.iter().map(|(key, s)| {
            let mut cells = vec![Cell::from(stage_name(s))];
            cells.extend(fields(s).into_iter().map(Cell::from));
            cells.push(Cell::from(whole_entries(&steps_of(s), steps_width)));
            Row::new(cells).style(style_of(key))
        });
        let widths = std::iter::once(Constraint::Length(name_width as u16))
            .chain(COLUMNS.iter().map(|&w| Constraint::Length(w)))
            .chain([Constraint::Min(0)]);
        let table = Table::new(rows, widths)
            .header(Row::new(std::iter::once("stage").chain(HEADER)).style(bold))
            .block(block);
        f.render_widget(table, area);
    } else {
        // Narrow: the numbers on one line, the steps on the next, each whole.
        let row = |name: &str, f: &[String]| {
            let mut line = format!("{name:<name_width$}");
            for (v, w) in f.iter().zip(COLUMNS) {
                line.push_str(&format!(" {v:>w$}", w = w as usize));
            }
            line
        };
        let header: Vec<String> = HEADER[..6].iter().map(|h| h.to_string()).collect();
        let mut lines = vec![Line::styled(row("stage", &header), bold)];
        for (key, s) in &state.stages {
            lines.push(Line::styled(row(&stage_name(s), &fields(s)), style_of(key)));
            lines.push(Line::styled(
                format!(
                    "  {}",
                    whole_entries(&steps_of(s), inner_width.saturating_sub(2))
                ),
                style_of(key),
            ));
        }
        f.render_widget(Paragraph::new(lines).block(block), area);
    }
}

/// The newest classification: its label, frames, inference time and latency in the title,
/// a bar per class, the model's name at the bottom (so the title keeps the times at 80
/// columns).
fn render_classification(f: &mut ratatui::Frame, state: &State, names: &[String], area: Rect) {
    let mut block = Block::default()
        .borders(Borders::ALL)
        .title(match &state.latest {
            Some(c) => format!(
                " {} · frames {}..{} · inference {:.1} ms · latency {:.1} ms ",
                c.label_name(),
                c.first_frame,
                c.last_frame,
                c.inference_us as f64 / 1e3,
                c.latency_us as f64 / 1e3,
            ),
            None => " waiting for the first classification ".to_string(),
        });
    if let Some(c) = &state.latest {
        block =
            block.title_bottom(Line::from(format!(" model {} ", c.model.as_str())).right_aligned());
    }
    let inner = block.inner(area);
    f.render_widget(block, area);
    if let Some(c) = &state.latest {
        let rows = Layout::vertical(vec![Constraint::Length(1); c.n_classes as usize]).split(inner);
        for (i, p) in c.probabilities().iter().enumerate() {
            let name = c.class_names[i].as_str();
            let g = Gauge::default()
                .gauge_style(Style::default().fg(colour_of(name, names)))
                .ratio(p.clamp(0.0, 1.0) as f64)
                .label(format!("{name:>8} {p:.2}"));
            f.render_widget(g, rows[i]);
        }
    }
}

/// One coloured cell per classification, newest right; the title is the colour legend.
fn render_timeline(f: &mut ratatui::Frame, state: &State, names: &[String], area: Rect) {
    let spans: Vec<Span> = state
        .timeline
        .iter()
        .map(|(l, _)| Span::styled("█", Style::default().fg(colour_of(l, names))))
        .collect();
    let mut legend = vec![Span::raw(" timeline, newest right: ")];
    for n in names {
        legend.push(Span::styled(
            format!("█ {n} "),
            Style::default().fg(colour_of(n, names)),
        ));
    }
    f.render_widget(
        Paragraph::new(Line::from(spans)).block(
            Block::default()
                .borders(Borders::ALL)
                .title(Line::from(legend)),
        ),
        area,
    );
}

/// The stage table's fixed columns after the stage's name: pid, in/s, out/s, backlog,
/// lag ms, drops.
const COLUMNS: [u16; 6] = [7, 8, 7, 7, 6, 5];
/// Their sum.
const FIXED_COLUMNS: usize = {
    let (mut sum, mut i) = (0, 0);
    while i < COLUMNS.len() {
        sum += COLUMNS[i] as usize;
        i += 1;
    }
    sum
};
/// The fewest columns the step timings take in the table; fewer, and they go below.
const STEPS_INLINE: usize = 40;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn picture_keeps_a_single_event_visible_and_the_aspect() {
        let (w, h) = (240, 180);
        let mut px = vec![0u8; w * h];
        px[90 * w + 120] = 255;
        let lines = picture(&px, w, h, 60, 22);
        assert_eq!(lines.len(), 22);
        assert!(lines.iter().all(|l| l.spans.len() <= 60));
        let hot = Color::Rgb(
            evgest_frames::colormap::JET_RGB[255][0],
            evgest_frames::colormap::JET_RGB[255][1],
            evgest_frames::colormap::JET_RGB[255][2],
        );
        let lit = lines
            .iter()
            .flat_map(|l| &l.spans)
            .filter(|s| s.style.fg == Some(hot) || s.style.bg == Some(hot))
            .count();
        assert_eq!(lit, 1, "the one event shows as one half-cell");
    }

    evgest_pipeline::declare_stats! {
        enum TestCounts {
            In = "in",
            Out = "out",
        }
    }

    evgest_pipeline::declare_stats! {
        enum TestSteps {
            Receive = "receive",
            Decode = "decode",
            Publish = "publish",
            CreateFrame = "create_frame",
        }
    }

    /// The view at `cols × rows`, as text, one string a row.
    fn rendered(state: &State, cols: u16, rows: u16) -> Vec<String> {
        let mut t = ratatui::Terminal::new(ratatui::backend::TestBackend::new(cols, rows)).unwrap();
        t.draw(|f| render(f, state)).unwrap();
        let b = t.backend().buffer().clone();
        (0..rows)
            .map(|y| (0..cols).map(|x| b[(x, y)].symbol().to_string()).collect())
            .collect()
    }

    fn busy_state() -> State {
        use evgest_wire::StageId;
        let mut state = State::default();
        for stage in [
            StageId::ACQUIRE,
            StageId::FRAMER,
            StageId::CLASSIFIER,
            StageId::BRIDGE,
            StageId::MONITOR,
        ] {
            let mut r = evgest_pipeline::stats::StatsRecorder::new::<TestCounts, TestSteps>(
                stage,
                "evgest-cell1",
                (TestCounts::In, TestCounts::Out),
                Duration::from_secs(1),
            );
            for (step, us) in [
                (TestSteps::Receive, 1234),
                (TestSteps::Decode, 87),
                (TestSteps::Publish, 3),
                (TestSteps::CreateFrame, 45),
            ] {
                r.time(step, Duration::from_micros(us));
            }
            state.stats(r.snapshot(0, 100));
        }
        let mut c = evgest_robot::payload::fixture::classification(7, 1, 0.93);
        c.latency_us = 11_900;
        state.classification(c);
        state.picture = Some((240, 180, vec![3; 240 * 180], 42));
        state
    }

    #[test]
    fn nothing_that_matters_is_cut_or_overprinted_at_80_by_24() {
        let state = busy_state();
        for (cols, rows) in [(80, 24), (100, 30), (140, 40)] {
            let view = rendered(&state, cols, rows);
            let text = view.join("\n");
            // The classification's title keeps its times, the model its line.
            assert!(
                text.contains("pick · frames 14..28 · inference 12.0 ms · latency 11.9 ms"),
                "{cols}×{rows}:\n{text}"
            );
            assert!(
                text.contains("model evgest-default"),
                "{cols}×{rows}:\n{text}"
            );
            // The timeline's legend, whole.
            assert!(
                text.contains("timeline, newest right: █ idle █ pick █ place █ screw"),
                "{cols}×{rows}:\n{text}"
            );
            // Every line with step timings: whole `name p50/p99µs` entries, and at its end
            // either the last entry or an ellipsis for those that did not fit.
            let known = ["receive", "decode", "publish", "create_frame", "cycle"];
            let mut step_lines = 0;
            for line in view.iter().filter(|l| l.contains("µs")) {
                step_lines += 1;
                let body = line.trim_matches(|c| c == '│' || c == ' ');
                for piece in body.split("  ").filter(|p| p.ends_with("µs")) {
                    let mut words = piece.split_whitespace().rev();
                    let (nums, name) = (words.next().unwrap(), words.next().unwrap_or(""));
                    assert!(
                        known.contains(&name) && nums.contains('/'),
                        "{cols}×{rows}: a cut step {piece:?} in {line:?}"
                    );
                }
                assert!(
                    body.ends_with("µs") || body.ends_with('…'),
                    "{cols}×{rows}: {line:?}"
                );
            }
            assert_eq!(
                step_lines, 5,
                "{cols}×{rows}: every stage's steps are shown\n{text}"
            );
            // Every stage's name, whole.
            for stage in ["acquire", "framer", "classifier", "bridge", "monitor"] {
                assert!(
                    text.contains(&format!("{stage} evgest-cell1")),
                    "{cols}×{rows}: {stage}"
                );
            }
        }
        // At 80 columns the picture gives way; wider, it is drawn.
        assert!(!rendered(&state, 80, 24).join("").contains("TBR frame 42"));
        assert!(
            rendered(&state, 140, 40)
                .join("")
                .contains("TBR frame 42 (240×180)")
        );
    }
}
