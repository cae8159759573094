//! The terminal view (ratatui): a row per stage, the latest classification, a timeline.

use crate::state::State;
use anyhow::Result;
use crossterm::event::{self, Event, KeyCode, KeyModifiers};
use ratatui::DefaultTerminal;
use ratatui::layout::{Constraint, Layout};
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
        self.terminal.draw(|f| {
            let names: Vec<String> = state
                .latest
                .map(|c| {
                    (0..c.n_classes as usize)
                        .map(|i| c.class_names[i].as_str().to_string())
                        .collect()
                })
                .unwrap_or_default();
            let n_classes = names.len().max(1) as u16;
            let [stages_area, middle, help] = Layout::vertical([
                Constraint::Length(state.stages.len() as u16 + 3),
                Constraint::Min(n_classes + 5),
                Constraint::Length(1),
            ])
            .areas(f.area());
            let [left, picture_area] =
                Layout::horizontal([Constraint::Min(40), Constraint::Length(62)]).areas(middle);
            let [class_area, timeline_area, _] = Layout::vertical([
                Constraint::Length(n_classes + 2),
                Constraint::Length(3),
                Constraint::Min(0),
            ])
            .areas(left);
            let title = match &state.picture {
                Some((w, h, _, i)) => format!(" TBR frame {i} ({w}×{h}) "),
                None => " TBR frame: waiting ".to_string(),
            };
            let block = Block::default().borders(Borders::ALL).title(title);
            let inner = block.inner(picture_area);
            f.render_widget(block, picture_area);
            if let Some((w, h, pixels, _)) = &state.picture {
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
            let bottleneck = state.bottleneck();
            let rows = state.stages.iter().map(|(key, s)| {
                let steps: Vec<String> = s
                    .timings()
                    .iter()
                    .filter(|t| t.count > 0)
                    .map(|t| format!("{} {:.0}/{:.0}µs", t.name.as_str(), t.p50_us, t.p99_us))
                    .collect();
                let style = if Some(*key) == bottleneck {
                    Style::default().fg(Color::Red).add_modifier(Modifier::BOLD)
                } else {
                    Style::default()
                };
                Row::new(vec![
                    Cell::from(format!("{} {}", s.stage.name(), s.instance.as_str())),
                    Cell::from(s.pid.to_string()),
                    Cell::from(format!("{:.0}", s.rate_in)),
                    Cell::from(format!("{:.0}", s.rate_out)),
                    Cell::from(s.backlog.to_string()),
                    Cell::from(format!("{:.1}", s.lag_us as f64 / 1e3)),
                    Cell::from(evgest_pipeline::report::total_drops(s).to_string()),
                    Cell::from(steps.join("  ")),
                ])
                .style(style)
            });
            let table = Table::new(
                rows,
                [
                    Constraint::Length(24),
                    Constraint::Length(8),
                    Constraint::Length(9),
                    Constraint::Length(9),
                    Constraint::Length(8),
                    Constraint::Length(9),
                    Constraint::Length(7),
                    Constraint::Min(20),
                ],
            )
            .header(
                Row::new([
                    "stage",
                    "pid",
                    "in/s",
                    "out/s",
                    "backlog",
                    "lag ms",
                    "drops",
                    "steps p50/p99",
                ])
                .style(Style::default().add_modifier(Modifier::BOLD)),
            )
            .block(
                Block::default()
                    .borders(Borders::ALL)
                    .title(" evgest: stages (red = saturating) "),
            );
            f.render_widget(table, stages_area);

            let block = Block::default()
                .borders(Borders::ALL)
                .title(match &state.latest {
                    Some(c) => format!(
                        " {} — frames {}..{}, inference {:.1} ms, latency {:.1} ms, model {} ",
                        c.label_name(),
                        c.first_frame,
                        c.last_frame,
                        c.inference_us as f64 / 1e3,
                        c.latency_us as f64 / 1e3,
                        c.model.as_str()
                    ),
                    None => " waiting for the first classification ".to_string(),
                });
            let inner = block.inner(class_area);
            f.render_widget(block, class_area);
            if let Some(c) = &state.latest {
                let rows = Layout::vertical(vec![Constraint::Length(1); c.n_classes as usize])
                    .split(inner);
                for (i, p) in c.probabilities().iter().enumerate() {
                    let name = c.class_names[i].as_str();
                    let g = Gauge::default()
                        .gauge_style(Style::default().fg(colour_of(name, &names)))
                        .ratio(p.clamp(0.0, 1.0) as f64)
                        .label(format!("{name:>8} {p:.2}"));
                    f.render_widget(g, rows[i]);
                }
            }
            // One coloured cell per classification; the title is the colour legend.
            let spans: Vec<Span> = state
                .timeline
                .iter()
                .map(|(l, _)| Span::styled("█", Style::default().fg(colour_of(l, &names))))
                .collect();
            let mut legend = vec![Span::raw(" timeline, newest right: ")];
            for n in &names {
                legend.push(Span::styled(
                    format!("█ {n} "),
                    Style::default().fg(colour_of(n, &names)),
                ));
            }
            f.render_widget(
                Paragraph::new(Line::from(spans)).block(
                    Block::default()
                        .borders(Borders::ALL)
                        .title(Line::from(legend)),
                ),
                timeline_area,
            );
            f.render_widget(Paragraph::new(" q / Esc / Ctrl-C: quit"), help);
        })?;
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
}
