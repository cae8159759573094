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
            let [stages_area, class_area, timeline_area, help] = Layout::vertical([
                Constraint::Length(state.stages.len() as u16 + 3),
                Constraint::Length(n_classes + 2),
                Constraint::Length(3),
                Constraint::Length(1),
            ])
            .areas(f.area());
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
                    Cell::from(evgest::report::total_drops(s).to_string()),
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
