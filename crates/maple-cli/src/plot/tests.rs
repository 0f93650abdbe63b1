use super::line::integer_ticks;
use super::*;

#[test]
fn writes_svg_and_png_for_every_panel_kind() {
    let dir = std::env::temp_dir().join(format!("maple-plot-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut s = Series::line("a", vec![(0.0, 1.0), (1.0, 2.0), (2.0, 1.5)], PALETTE[0]);
    s.band = Some(vec![(0.5, 1.5), (1.5, 2.5), (1.0, 2.0)]);
    let mut st = Series::line("b", vec![(0.0, 0.0), (1.0, 1.0), (2.0, 0.5)], PALETTE[1]);
    st.style = Style::Step;
    let bar = |h: f64| Some(Bar { height: h, whisker: Some(0.3), points: vec![h - 0.2, h + 0.2] });
    let fig = Figure {
        title: "test".into(),
        cols: 5,
        panel_size: (300, 240),
        panels: vec![
            Panel::Line(LinePlot {
                title: "lines".into(),
                x_label: "x".into(),
                y_label: "y".into(),
                series: vec![s, st],
                ref_lines: vec![RefLine { name: "ref".into(), y: 2.2, color: PALETTE[2] }],
                y_range: None,
                legend: LegendPos::LowerRight,
                integer_x: false,
            }),
            Panel::Bars(BarPlot {
                title: "bars".into(),
                x_label: String::new(),
                y_label: "v".into(),
                categories: vec!["p".into(), "q".into()],
                members: vec![BarMember::plain("m", PALETTE[3], &[1.0, -2.0])],
                marks: Vec::new(),
                legend: BarLegend::Inside(LegendPos::UpperRight),
            }),
            Panel::Bars(BarPlot {
                title: "whiskers".into(),
                x_label: "H".into(),
                y_label: "score".into(),
                categories: vec!["5".into(), "10".into(), "40".into()],
                members: vec![
                    BarMember {
                        name: "m=7".into(),
                        color: TAB10[0],
                        bars: vec![bar(1.0), None, bar(2.0)],
                    },
                    BarMember {
                        name: "m=20".into(),
                        color: TAB10[1],
                        bars: vec![bar(1.5), bar(3.0), bar(0.5)],
                    },
                ],
                marks: vec![
                    BarMark { name: "best".into(), shape: MarkShape::Triangle, at: vec![(1, 1)] },
                    BarMark {
                        name: "loosest".into(),
                        shape: MarkShape::Cross,
                        at: vec![(0, 2), (1, 2), (5, 9)],
                    },
                ],
                legend: BarLegend::Right(100),
            }),
            Panel::Grid(Grid {
                title: "grid".into(),
                rows: vec!["r0".into()],
                cols: vec!["0".into(), "1".into()],
                x_label: "step".into(),
                cells: vec![vec![("↑".into(), PALETTE[1]), ("→".into(), PALETTE[0])]],
            }),
            Panel::Heatmap(Heatmap {
                title: "heat".into(),
                x_label: "λ".into(),
                y_label: "m".into(),
                cols: vec!["1.0".into(), "0.25".into()],
                rows: vec!["7".into(), "20".into()],
                cells: vec![
                    vec![
                        Some(HeatCell {
                            value: 1.0,
                            lines: vec!["1.0 ± 0.1".into()],
                            outline: false,
                        }),
                        None,
                    ],
                    vec![
                        Some(HeatCell {
                            value: 3.0,
                            lines: vec!["3.0 ± 0.2".into(), "best".into()],
                            outline: true,
                        }),
                        Some(HeatCell {
                            value: 2.0,
                            lines: vec!["2.0 ± –".into()],
                            outline: false,
                        }),
                    ],
                ],
            }),
        ],
    };
    fig.save(&dir.join("fig")).unwrap();
    let svg = std::fs::read_to_string(dir.join("fig.svg")).unwrap();
    assert!(svg.contains("lines") && svg.contains("bars") && svg.contains("best"));
    // Categorical axes: a tick per category and nothing else (the line plot's x ticks
    // come first; the bars, grid and heatmap follow in order).
    let (x, y) = svg_tick_labels(&svg);
    let cats: Vec<&str> = x.iter().map(String::as_str).skip_while(|t| *t != "p").collect();
    assert_eq!(cats, ["p", "q", "5", "10", "40", "0", "1", "1.0", "0.25"]);
    assert!(y.ends_with(&["r0".to_string(), "20".to_string(), "7".to_string()]), "{y:?}");
    let png = std::fs::read(dir.join("fig.png")).unwrap();
    assert_eq!(&png[1..4], b"PNG");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn integer_axes_tick_integers_only() {
    assert_eq!(integer_ticks(1.0, 4.0), [1.0, 2.0, 3.0, 4.0]);
    assert_eq!(integer_ticks(0.0, 10.0), (0..=10).map(f64::from).collect::<Vec<_>>());
    assert_eq!(
        integer_ticks(1.0, 1000.0),
        (1..=10).map(|k| f64::from(100 * k)).collect::<Vec<_>>()
    );
    assert_eq!(integer_ticks(0.5, 23.0), [5.0, 10.0, 15.0, 20.0]);
    assert!(integer_ticks(0.2, 0.8).is_empty());
}
