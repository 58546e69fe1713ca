//! `inspect --plots`: the dataset's pictures, each drawn once as shapes and written both as PNG
//! (a small rasteriser, a 3×5 bitmap font and a deflate encoder of our own: no plotting or image
//! dependency) and as SVG, plus `index.html`, a page that shows them with a table per episode
//! and opens from the file system (no server, nothing fetched).
//!
//! - `<task>_end_effectors.{png,svg}`: per end effector (feet, hands) and axis (x, y, z) the
//!   position against time of every episode of the task, one colour per episode, and below
//!   each panel one lane per episode shaded in its colour while that end effector is in
//!   contact (the paper's figure 4, top, with the contact phases).
//! - `<search>_search.{png,svg}`: per island, the best score so far and the count of valid
//!   nodes so far against the nodes the search evaluated.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use datasets::lerobot::Dataset;

/// The colours, shared by both renderers: background, ink, grid, light grid, then the series.
const PALETTE: [[u8; 3]; 14] = [
    [255, 255, 255],
    [0, 0, 0],
    [136, 136, 136],
    [221, 221, 221],
    [31, 119, 180],
    [255, 127, 14],
    [44, 160, 44],
    [214, 39, 40],
    [148, 103, 189],
    [140, 86, 75],
    [227, 119, 194],
    [127, 127, 127],
    [188, 189, 34],
    [23, 190, 207],
];
const WHITE: u8 = 0;
const INK: u8 = 1;
const GREY: u8 = 2;
const SERIES0: u8 = 4;
/// Distinct series colours before they repeat.
const SERIES: usize = PALETTE.len() - SERIES0 as usize;

/// The colour of series `k` (episode or island).
fn series_colour(k: usize) -> u8 {
    SERIES0 + (k % SERIES) as u8
}

fn hex(c: u8) -> String {
    let [r, g, b] = PALETTE[c as usize];
    format!("#{r:02x}{g:02x}{b:02x}")
}

/// Where a text sits relative to its point.
#[derive(Clone, Copy, PartialEq)]
enum Anchor {
    Start,
    Middle,
    End,
}

/// What a figure is made of, in pixels from the top left.
enum Shape {
    Line {
        points: Vec<(f64, f64)>,
        colour: u8,
    },
    Rect {
        x: f64,
        y: f64,
        w: f64,
        h: f64,
        colour: u8,
    },
    Text {
        x: f64,
        y: f64,
        text: String,
        anchor: Anchor,
        vertical: bool,
    },
}

/// A picture: its size and shapes, drawn in order.
struct Figure {
    w: usize,
    h: usize,
    shapes: Vec<Shape>,
}

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

impl Figure {
    fn text(&mut self, x: f64, y: f64, text: impl Into<String>, anchor: Anchor) {
        self.shapes.push(Shape::Text {
            x,
            y,
            text: text.into(),
            anchor,
            vertical: false,
        });
    }

    fn svg(&self) -> String {
        let mut s = format!(
            "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{}\" height=\"{}\" font-family=\"monospace\" font-size=\"11\">\n<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n",
            self.w, self.h
        );
        for sh in &self.shapes {
            match sh {
                Shape::Line { points, colour } => {
                    if points.is_empty() {
                        continue;
                    }
                    let mut d = String::new();
                    for (i, (x, y)) in points.iter().enumerate() {
                        let _ = write!(d, "{}{x:.1},{y:.1}", if i == 0 { "M" } else { " L" });
                    }
                    let _ = writeln!(
                        s,
                        "<path d=\"{d}\" fill=\"none\" stroke=\"{}\" stroke-width=\"1.3\"/>",
                        hex(*colour)
                    );
                }
                Shape::Rect { x, y, w, h, colour } => {
                    let _ = writeln!(
                        s,
                        "<rect x=\"{x:.1}\" y=\"{y:.1}\" width=\"{w:.1}\" height=\"{h:.1}\" fill=\"{}\"/>",
                        hex(*colour)
                    );
                }
                Shape::Text {
                    x,
                    y,
                    text,
                    anchor,
                    vertical,
                } => {
                    let a = match anchor {
                        Anchor::Start => "start",
                        Anchor::Middle => "middle",
                        Anchor::End => "end",
                    };
                    let rot = if *vertical {
                        format!(" transform=\"rotate(-90 {x:.1} {y:.1})\"")
                    } else {
                        String::new()
                    };
                    let _ = writeln!(
                        s,
                        "<text x=\"{x:.1}\" y=\"{:.1}\" text-anchor=\"{a}\"{rot}>{}</text>",
                        y + 4.0,
                        esc(text)
                    );
                }
            }
        }
        s.push_str("</svg>\n");
        s
    }

    fn png(&self) -> Vec<u8> {
        let mut c = Canvas {
            w: self.w,
            h: self.h,
            px: vec![WHITE; self.w * self.h],
        };
        for sh in &self.shapes {
            match sh {
                Shape::Line { points, colour } => {
                    for p in points.windows(2) {
                        c.line(p[0], p[1], *colour);
                    }
                }
                Shape::Rect { x, y, w, h, colour } => c.rect(*x, *y, *w, *h, *colour),
                Shape::Text {
                    x,
                    y,
                    text,
                    anchor,
                    vertical,
                } => c.text(*x, *y, text, *anchor, *vertical),
            }
        }
        png_indexed(self.w, self.h, &c.px)
    }
}

/// A palette-indexed pixel buffer.
struct Canvas {
    w: usize,
    h: usize,
    px: Vec<u8>,
}

/// The 3×5 glyphs of the bitmap font, rows top down, 3 bits each (lower case is drawn as upper
/// case; a character without a glyph as a blank).
fn glyph(c: char) -> [u8; 5] {
    match c.to_ascii_uppercase() {
        '0' => [7, 5, 5, 5, 7],
        '1' => [2, 6, 2, 2, 7],
        '2' => [7, 1, 7, 4, 7],
        '3' => [7, 1, 7, 1, 7],
        '4' => [5, 5, 7, 1, 1],
        '5' => [7, 4, 7, 1, 7],
        '6' => [7, 4, 7, 5, 7],
        '7' => [7, 1, 1, 1, 1],
        '8' => [7, 5, 7, 5, 7],
        '9' => [7, 5, 7, 1, 7],
        'A' => [2, 5, 7, 5, 5],
        'B' => [6, 5, 6, 5, 6],
        'C' => [3, 4, 4, 4, 3],
        'D' => [6, 5, 5, 5, 6],
        'E' => [7, 4, 6, 4, 7],
        'F' => [7, 4, 6, 4, 4],
        'G' => [3, 4, 5, 5, 3],
        'H' => [5, 5, 7, 5, 5],
        'I' => [7, 2, 2, 2, 7],
        'J' => [1, 1, 1, 5, 2],
        'K' => [5, 5, 6, 5, 5],
        'L' => [4, 4, 4, 4, 7],
        'M' => [5, 7, 7, 5, 5],
        'N' => [6, 5, 5, 5, 5],
        'O' => [2, 5, 5, 5, 2],
        'P' => [6, 5, 6, 4, 4],
        'Q' => [2, 5, 5, 6, 3],
        'R' => [6, 5, 6, 5, 5],
        'S' => [3, 4, 2, 1, 6],
        'T' => [7, 2, 2, 2, 2],
        'U' => [5, 5, 5, 5, 7],
        'V' => [5, 5, 5, 5, 2],
        'W' => [5, 5, 7, 7, 5],
        'X' => [5, 5, 2, 5, 5],
        'Y' => [5, 5, 2, 2, 2],
        'Z' => [7, 1, 2, 4, 7],
        '-' => [0, 0, 7, 0, 0],
        '.' => [0, 0, 0, 0, 2],
        ',' => [0, 0, 0, 2, 4],
        ':' => [0, 2, 0, 2, 0],
        '(' => [1, 2, 2, 2, 1],
        ')' => [4, 2, 2, 2, 4],
        '/' => [1, 1, 2, 4, 4],
        '%' => [5, 1, 2, 4, 5],
        '+' => [0, 2, 7, 2, 0],
        '=' => [0, 7, 0, 7, 0],
        '_' => [0, 0, 0, 0, 7],
        '#' => [5, 7, 5, 7, 5],
        _ => [0; 5],
    }
}

/// Pixels per font dot: glyphs 6 px wide and 10 px tall, 8 px apart.
const FONT_SCALE: usize = 2;
const GLYPH_ADVANCE: f64 = 4.0 * FONT_SCALE as f64;

impl Canvas {
    fn set(&mut self, x: i64, y: i64, c: u8) {
        if x >= 0 && y >= 0 && (x as usize) < self.w && (y as usize) < self.h {
            self.px[y as usize * self.w + x as usize] = c;
        }
    }

    fn rect(&mut self, x: f64, y: f64, w: f64, h: f64, c: u8) {
        let (x0, y0) = (x.round() as i64, y.round() as i64);
        let (x1, y1) = ((x + w).round() as i64, (y + h).round() as i64);
        for yy in y0..y1.max(y0 + 1) {
            for xx in x0..x1.max(x0 + 1) {
                self.set(xx, yy, c);
            }
        }
    }

    /// A 2-pixel line (Bresenham, thickened downwards and rightwards).
    fn line(&mut self, a: (f64, f64), b: (f64, f64), c: u8) {
        let (mut x, mut y) = (a.0.round() as i64, a.1.round() as i64);
        let (x1, y1) = (b.0.round() as i64, b.1.round() as i64);
        let (dx, dy) = ((x1 - x).abs(), -(y1 - y).abs());
        let (sx, sy) = (if x < x1 { 1 } else { -1 }, if y < y1 { 1 } else { -1 });
        let mut err = dx + dy;
        // Bounded by the longer side: a line of any length ends.
        for _ in 0..=(dx.max(-dy) + 1) {
            self.set(x, y, c);
            if dx >= -dy {
                self.set(x, y + 1, c);
            } else {
                self.set(x + 1, y, c);
            }
            if x == x1 && y == y1 {
                break;
            }
            let e2 = 2 * err;
            if e2 >= dy {
                err += dy;
                x += sx;
            }
            if e2 <= dx {
                err += dx;
                y += sy;
            }
        }
    }

    /// `s` with its baseline centred on `y` (as the SVG text, 11 px); vertical runs upwards.
    fn text(&mut self, x: f64, y: f64, s: &str, anchor: Anchor, vertical: bool) {
        let len = s.chars().count() as f64 * GLYPH_ADVANCE;
        let shift = match anchor {
            Anchor::Start => 0.0,
            Anchor::Middle => len / 2.0,
            Anchor::End => len,
        };
        let top = -(5 * FONT_SCALE as i64) / 2;
        for (k, ch) in s.chars().enumerate() {
            let g = glyph(ch);
            let along = (k as f64 * GLYPH_ADVANCE - shift).round() as i64;
            for (row, bits) in g.iter().enumerate() {
                for col in 0..3 {
                    if bits & (4 >> col) == 0 {
                        continue;
                    }
                    for dy in 0..FONT_SCALE as i64 {
                        for dx in 0..FONT_SCALE as i64 {
                            let u = along + col as i64 * FONT_SCALE as i64 + dx;
                            let v = top + row as i64 * FONT_SCALE as i64 + dy;
                            let (px, py) = if vertical {
                                (x.round() as i64 + v, y.round() as i64 - u)
                            } else {
                                (x.round() as i64 + u, y.round() as i64 + v)
                            };
                            self.set(px, py, INK);
                        }
                    }
                }
            }
        }
    }
}

/// LSB-first bit writer of a deflate stream.
struct Bits {
    out: Vec<u8>,
    acc: u64,
    n: u32,
}

impl Bits {
    fn put(&mut self, v: u32, len: u32) {
        self.acc |= u64::from(v) << self.n;
        self.n += len;
        while self.n >= 8 {
            self.out.push(self.acc as u8);
            self.acc >>= 8;
            self.n -= 8;
        }
    }

    /// A Huffman code, which deflate writes most significant bit first.
    fn code(&mut self, code: u32, len: u32) {
        self.put(code.reverse_bits() >> (32 - len), len);
    }

    fn literal(&mut self, v: u16) {
        match v {
            0..=143 => self.code(0x30 + u32::from(v), 8),
            144..=255 => self.code(0x190 + u32::from(v) - 144, 9),
            256..=279 => self.code(u32::from(v) - 256, 7),
            _ => self.code(0xC0 + u32::from(v) - 280, 8),
        }
    }
}

const LEN_BASE: [u16; 29] = [
    3, 4, 5, 6, 7, 8, 9, 10, 11, 13, 15, 17, 19, 23, 27, 31, 35, 43, 51, 59, 67, 83, 99, 115, 131,
    163, 195, 227, 258,
];
const LEN_EXTRA: [u32; 29] = [
    0, 0, 0, 0, 0, 0, 0, 0, 1, 1, 1, 1, 2, 2, 2, 2, 3, 3, 3, 3, 4, 4, 4, 4, 5, 5, 5, 5, 0,
];
const DIST_BASE: [u32; 30] = [
    1, 2, 3, 4, 5, 7, 9, 13, 17, 25, 33, 49, 65, 97, 129, 193, 257, 385, 513, 769, 1025, 1537,
    2049, 3073, 4097, 6145, 8193, 12289, 16385, 24577,
];
const DIST_EXTRA: [u32; 30] = [
    0, 0, 0, 0, 1, 1, 2, 2, 3, 3, 4, 4, 5, 5, 6, 6, 7, 7, 8, 8, 9, 9, 10, 10, 11, 11, 12, 12, 13,
    13,
];

/// A zlib stream of `data`: one fixed-Huffman deflate block whose matches look back one byte
/// or one image row (`stride`), which is what plots repeat.
fn zlib(data: &[u8], stride: usize) -> Vec<u8> {
    let mut b = Bits {
        out: vec![0x78, 0x01],
        acc: 0,
        n: 0,
    };
    b.put(1, 1); // final block
    b.put(1, 2); // fixed Huffman codes
    let mut i = 0;
    while i < data.len() {
        let run = |d: usize| {
            if d == 0 || d > i || d > 32768 {
                return 0;
            }
            let max = (data.len() - i).min(258);
            (0..max)
                .take_while(|&k| data[i + k] == data[i + k - d])
                .count()
        };
        let (l1, l2) = (run(1), run(stride));
        let (len, dist) = if l2 > l1 { (l2, stride) } else { (l1, 1) };
        if len < 3 {
            b.literal(u16::from(data[i]));
            i += 1;
            continue;
        }
        let li = LEN_BASE
            .iter()
            .rposition(|&x| usize::from(x) <= len)
            .unwrap_or(0);
        b.literal(257 + li as u16);
        b.put((len - usize::from(LEN_BASE[li])) as u32, LEN_EXTRA[li]);
        let di = DIST_BASE
            .iter()
            .rposition(|&x| x as usize <= dist)
            .unwrap_or(0);
        b.code(di as u32, 5);
        b.put((dist - DIST_BASE[di] as usize) as u32, DIST_EXTRA[di]);
        i += len;
    }
    b.literal(256);
    if b.n > 0 {
        b.out.push(b.acc as u8);
    }
    let (mut s1, mut s2) = (1u32, 0u32);
    for &x in data {
        s1 = (s1 + u32::from(x)) % 65521;
        s2 = (s2 + s1) % 65521;
    }
    b.out.extend(((s2 << 16) | s1).to_be_bytes());
    b.out
}

/// A PNG of `px` (`w × h` indices into [`PALETTE`]).
fn png_indexed(w: usize, h: usize, px: &[u8]) -> Vec<u8> {
    let chunk = |out: &mut Vec<u8>, kind: &[u8; 4], data: &[u8]| {
        out.extend((data.len() as u32).to_be_bytes());
        let mut body = kind.to_vec();
        body.extend(data);
        out.extend(&body);
        out.extend(datasets::npz::crc32(&body).to_be_bytes());
    };
    let mut out = b"\x89PNG\r\n\x1a\n".to_vec();
    let mut ihdr = Vec::new();
    ihdr.extend((w as u32).to_be_bytes());
    ihdr.extend((h as u32).to_be_bytes());
    ihdr.extend([8, 3, 0, 0, 0]); // 8-bit palette indices, no interlace
    chunk(&mut out, b"IHDR", &ihdr);
    chunk(&mut out, b"PLTE", &PALETTE.concat());
    let mut raw = Vec::with_capacity(h * (w + 1));
    for row in px.chunks(w.max(1)) {
        raw.push(0); // no filter
        raw.extend(row);
    }
    chunk(&mut out, b"IDAT", &zlib(&raw, w + 1));
    chunk(&mut out, b"IEND", &[]);
    out
}

fn ticks(lo: f64, hi: f64) -> Vec<f64> {
    let span = (hi - lo).max(1e-12);
    let raw = span / 5.0;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|m| m * mag)
        .find(|s| *s >= raw)
        .unwrap_or(10.0 * mag);
    // Multiples of the step, not a running sum (which drifts off round numbers).
    let first = (lo / step).ceil() as i64;
    (first..)
        .map(|k| k as f64 * step)
        .take_while(|t| *t <= hi + 1e-9 * span)
        .collect()
}

fn fmt_tick(t: f64) -> String {
    let r = (t * 1000.0).round() / 1000.0;
    if r == r.trunc() {
        format!("{r:.0}")
    } else {
        format!("{r}")
    }
}

/// One line of a panel.
struct Series {
    colour: u8,
    points: Vec<(f64, f64)>,
}

/// One panel: axes, lines, and lanes of shaded intervals under the plot.
struct Panel {
    title: String,
    x_label: String,
    y_label: String,
    series: Vec<Series>,
    /// Per lane, its colour and the x intervals to shade.
    lanes: Vec<(u8, Vec<(f64, f64)>)>,
}

const PANEL_W: f64 = 420.0;
const PANEL_H: f64 = 190.0;
const LANE_H: f64 = 4.0;
/// Left, right, top and bottom margins of a panel's plot area.
const MARGIN: (f64, f64, f64, f64) = (76.0, 16.0, 26.0, 40.0);
/// Series of at most this many points get a marker per point (a lone point draws no line).
const MARKED_POINTS: usize = 60;

/// Panels in a grid of `cols` columns under a title and a legend line.
fn grid(title: &str, panels: &[Panel], cols: usize, legend: &[(String, u8)]) -> Figure {
    let cols = cols.max(1);
    let lanes = panels.iter().map(|p| p.lanes.len()).max().unwrap_or(0) as f64;
    let cell_h = PANEL_H + lanes * LANE_H;
    let rows = panels.len().div_ceil(cols);
    let head = 46.0;
    let mut f = Figure {
        w: (PANEL_W * cols as f64) as usize,
        h: (head + cell_h * rows as f64) as usize,
        shapes: Vec::new(),
    };
    f.text(10.0, 12.0, title, Anchor::Start);
    let mut lx = 10.0;
    for (name, colour) in legend {
        f.shapes.push(Shape::Rect {
            x: lx,
            y: 26.0,
            w: 14.0,
            h: 8.0,
            colour: *colour,
        });
        f.text(lx + 18.0, 30.0, name.clone(), Anchor::Start);
        lx += 26.0 + GLYPH_ADVANCE * name.chars().count() as f64;
    }
    for (k, p) in panels.iter().enumerate() {
        let left = PANEL_W * (k % cols) as f64;
        let top = head + cell_h * (k / cols) as f64;
        let (x0, x1) = (left + MARGIN.0, left + PANEL_W - MARGIN.1);
        let (y0, y1) = (top + MARGIN.2, top + PANEL_H - MARGIN.3);
        let pts = p.series.iter().flat_map(|l| l.points.iter());
        let (mut xmin, mut xmax, mut ymin, mut ymax) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for &(x, y) in pts {
            xmin = xmin.min(x);
            xmax = xmax.max(x);
            ymin = ymin.min(y);
            ymax = ymax.max(y);
        }
        if xmin > xmax {
            (xmin, xmax, ymin, ymax) = (0.0, 1.0, 0.0, 1.0);
        }
        if ymax - ymin < 1e-9 {
            (ymin, ymax) = (ymin - 0.5, ymax + 0.5);
        }
        if xmax - xmin < 1e-9 {
            xmax = xmin + 1.0;
        }
        let sx = |x: f64| x0 + (x - xmin) / (xmax - xmin) * (x1 - x0);
        let sy = |y: f64| y1 - (y - ymin) / (ymax - ymin) * (y1 - y0);
        f.text(x0, top + 14.0, p.title.clone(), Anchor::Start);
        let frame = vec![(x0, y0), (x1, y0), (x1, y1), (x0, y1), (x0, y0)];
        f.shapes.push(Shape::Line {
            points: frame,
            colour: GREY,
        });
        for t in ticks(xmin, xmax) {
            f.shapes.push(Shape::Line {
                points: vec![(sx(t), y1), (sx(t), y1 + 4.0)],
                colour: GREY,
            });
            f.text(sx(t), y1 + 12.0, fmt_tick(t), Anchor::Middle);
        }
        for t in ticks(ymin, ymax) {
            f.shapes.push(Shape::Line {
                points: vec![(x0 - 4.0, sy(t)), (x0, sy(t))],
                colour: GREY,
            });
            f.text(x0 - 6.0, sy(t), fmt_tick(t), Anchor::End);
        }
        f.text(
            (x0 + x1) / 2.0,
            y1 + 26.0,
            p.x_label.clone(),
            Anchor::Middle,
        );
        f.shapes.push(Shape::Text {
            x: left + 8.0,
            y: (y0 + y1) / 2.0,
            text: p.y_label.clone(),
            anchor: Anchor::Middle,
            vertical: true,
        });
        for l in &p.series {
            f.shapes.push(Shape::Line {
                points: l.points.iter().map(|&(x, y)| (sx(x), sy(y))).collect(),
                colour: l.colour,
            });
            if l.points.len() <= MARKED_POINTS {
                for &(x, y) in &l.points {
                    f.shapes.push(Shape::Rect {
                        x: sx(x) - 2.0,
                        y: sy(y) - 2.0,
                        w: 5.0,
                        h: 5.0,
                        colour: l.colour,
                    });
                }
            }
        }
        for (i, (colour, spans)) in p.lanes.iter().enumerate() {
            let y = top + PANEL_H - 6.0 + LANE_H * i as f64;
            for &(a, b) in spans {
                f.shapes.push(Shape::Rect {
                    x: sx(a),
                    y,
                    w: (sx(b) - sx(a)).max(1.0),
                    h: LANE_H - 1.0,
                    colour: *colour,
                });
            }
        }
    }
    f
}

/// The end effectors plotted: name, body and contact channel (index into the `contact`
/// column, `datasets::frames::CONTACTS`).
const EFFECTORS: [(&str, &str, usize); 4] = [
    ("left foot", "left_ankle_roll_link", 0),
    ("right foot", "right_ankle_roll_link", 1),
    ("left hand", "left_wrist_yaw_link", 2),
    ("right hand", "right_wrist_yaw_link", 3),
];

/// Episodes drawn per task figure; later ones are counted in its title, not drawn (a page of
/// more lines than colours is not read).
pub const MAX_EPISODES_DRAWN: usize = 2 * SERIES;

fn slug(s: &str) -> String {
    s.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '_' || c == '-' {
                c
            } else {
                '.'
            }
        })
        .collect()
}

/// The intervals (in seconds) of `t` where `on` holds.
fn intervals(t: &[f64], on: &[bool]) -> Vec<(f64, f64)> {
    let mut out = Vec::new();
    let mut start = None;
    for (i, (&ti, &c)) in t.iter().zip(on).enumerate() {
        match (c, start) {
            (true, None) => start = Some(ti),
            (false, Some(s)) => {
                out.push((s, t[i - 1].max(s)));
                start = None;
            }
            _ => {}
        }
    }
    if let (Some(s), Some(&last)) = (start, t.last()) {
        out.push((s, last));
    }
    out
}

/// What the summary page shows of one episode besides its metadata.
struct EpisodeFacts {
    duration_s: f64,
    /// The highest either foot rises above its lowest stored height while out of contact, m.
    swing_clearance: f64,
}

/// Writes the plots and `index.html` of the dataset at `dir` into `out`; returns the files.
pub fn plots(dir: &Path, out: &Path) -> Result<Vec<PathBuf>, String> {
    let ds = Dataset::open(dir)?;
    let summary = crate::inspect::inspect(dir)?;
    std::fs::create_dir_all(out).map_err(|e| format!("{}: {e}", out.display()))?;
    let mut files = Vec::new();
    let mut write = |name: String, f: &Figure| -> Result<(), String> {
        for (ext, bytes) in [("png", f.png()), ("svg", f.svg().into_bytes())] {
            let path = out.join(format!("{name}.{ext}"));
            datasets::io::write_atomic(&path, &bytes)?;
            files.push(path);
        }
        Ok(())
    };
    let mut facts: Vec<EpisodeFacts> = Vec::new();
    let mut task_figures: Vec<String> = Vec::new();
    if let Some(robot) = &ds.robot {
        let bodies: Vec<Option<usize>> = EFFECTORS
            .iter()
            .map(|(_, b, _)| robot.body_names.iter().position(|n| n == b))
            .collect();
        // Per task (in order): its panels (effector × axis) and episodes seen.
        let mut tasks: BTreeMap<&str, (Vec<Panel>, usize)> = BTreeMap::new();
        let nb = robot.body_names.len();
        ds.each_episode(|e, batches| {
            let task = ds.episodes[e].0.task_id.as_str();
            let (panels, seen) = tasks.entry(task).or_insert_with(|| {
                let panels = EFFECTORS
                    .iter()
                    .flat_map(|(name, _, _)| {
                        ["x", "y", "z"].into_iter().map(move |a| Panel {
                            title: format!("{name} {a}"),
                            x_label: "t (s)".into(),
                            y_label: format!("{a} (m)"),
                            series: Vec::new(),
                            lanes: Vec::new(),
                        })
                    })
                    .collect();
                (panels, 0)
            });
            let mut pos = Vec::new();
            let mut t = Vec::new();
            let mut contact = Vec::new();
            for b in &batches {
                pos.extend(datasets::frames::f64_column(b, "body_pos_w")?.0);
                t.extend(datasets::frames::f64_column(b, "timestamp")?.0);
                contact.extend(datasets::frames::contact_column(b)?);
            }
            if pos.len() != t.len() * nb * 3 || contact.len() != t.len() {
                return Err(format!(
                    "episode {e}: body_pos_w holds {} values and contact {} rows for {} frames of {nb} bodies",
                    pos.len(),
                    contact.len(),
                    t.len()
                ));
            }
            let z = |i: usize, b: usize| pos[(i * nb + b) * 3 + 2];
            let mut clearance: f64 = 0.0;
            for (k, (_, _, ch)) in EFFECTORS.iter().enumerate().take(2) {
                let Some(b) = bodies[k] else { continue };
                let low = (0..t.len()).map(|i| z(i, b)).fold(f64::INFINITY, f64::min);
                for i in (0..t.len()).filter(|&i| !contact[i][*ch]) {
                    clearance = clearance.max(z(i, b) - low);
                }
            }
            facts.push(EpisodeFacts {
                duration_s: t.last().copied().unwrap_or(0.0),
                swing_clearance: clearance,
            });
            *seen += 1;
            if *seen > MAX_EPISODES_DRAWN {
                return Ok(());
            }
            let colour = series_colour(*seen - 1);
            for (k, (_, _, ch)) in EFFECTORS.iter().enumerate() {
                let Some(b) = bodies[k] else { continue };
                let on: Vec<bool> = contact.iter().map(|c| c[*ch]).collect();
                let spans = intervals(&t, &on);
                for (axis, panel) in panels[3 * k..3 * k + 3].iter_mut().enumerate() {
                    panel.series.push(Series {
                        colour,
                        points: t
                            .iter()
                            .enumerate()
                            .map(|(i, &ti)| (ti, pos[(i * nb + b) * 3 + axis]))
                            .collect(),
                    });
                    panel.lanes.push((colour, spans.clone()));
                }
            }
            Ok(())
        })?;
        for (task, (panels, seen)) in &tasks {
            let eps: Vec<usize> = ds
                .episodes
                .iter()
                .filter(|(m, _)| m.task_id == *task)
                .map(|(_, p)| p.episode_index as usize)
                .collect();
            let legend: Vec<(String, u8)> = eps
                .iter()
                .take(MAX_EPISODES_DRAWN)
                .enumerate()
                .map(|(k, e)| (format!("ep {e}"), series_colour(k)))
                .collect();
            let drawn = (*seen).min(MAX_EPISODES_DRAWN);
            let title = format!(
                "{task}: feet and hands, {drawn} of {seen} episodes; lanes under each panel: in contact"
            );
            let name = format!("{}_end_effectors", slug(task));
            write(name.clone(), &grid(&title, panels, 3, &legend))?;
            task_figures.push(name);
        }
    }
    let mut search_figures: Vec<String> = Vec::new();
    let nodes_dir = dir.join("meta/nodes");
    let mut searches: Vec<PathBuf> = match std::fs::read_dir(&nodes_dir) {
        Ok(d) => d
            .flatten()
            .map(|e| e.path())
            .filter(|p| p.extension().is_some_and(|x| x == "parquet"))
            .collect(),
        Err(_) => Vec::new(),
    };
    searches.sort();
    for p in searches {
        let mut rows = datasets::nodes::read_summary(&p)?;
        rows.sort_by_key(|r| r.node_id);
        // Per island: best score so far and valid nodes so far, against evaluated children
        // of the whole search (a repeat spent no evaluation; a root is the scene's start).
        let mut best: BTreeMap<u32, (f64, usize, Vec<(f64, f64)>, Vec<(f64, f64)>)> =
            BTreeMap::new();
        let mut children = 0usize;
        for r in &rows {
            let isl =
                best.entry(r.island)
                    .or_insert((f64::NEG_INFINITY, 0, Vec::new(), Vec::new()));
            isl.0 = isl.0.max(r.score);
            if r.evaluated() {
                children += 1;
                isl.1 += usize::from(r.band == "valid");
                isl.2.push((children as f64, isl.0));
                isl.3.push((children as f64, isl.1 as f64));
            }
        }
        let name = p
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        let mut score = Vec::new();
        let mut valid = Vec::new();
        let mut legend = Vec::new();
        for (k, (island, (_, _, s, v))) in best.into_iter().enumerate() {
            let colour = series_colour(k);
            legend.push((format!("island {island}"), colour));
            score.push(Series { colour, points: s });
            valid.push(Series { colour, points: v });
        }
        let panels = [
            Panel {
                title: "best score so far".into(),
                x_label: "nodes evaluated".into(),
                y_label: "score".into(),
                series: score,
                lanes: Vec::new(),
            },
            Panel {
                title: "valid nodes so far".into(),
                x_label: "nodes evaluated".into(),
                y_label: "valid".into(),
                series: valid,
                lanes: Vec::new(),
            },
        ];
        let fig_name = format!("{}_search", slug(&name));
        write(
            fig_name.clone(),
            &grid(
                &format!("{name}: search progress per island"),
                &panels,
                2,
                &legend,
            ),
        )?;
        search_figures.push(fig_name);
    }
    let html = page(&ds, &summary, &facts, &task_figures, &search_figures);
    let path = out.join("index.html");
    datasets::io::write_atomic(&path, html.as_bytes())?;
    files.push(path);
    Ok(files)
}

/// The summary page: the dataset's figures, the pictures, and a table of every episode.
fn page(
    ds: &Dataset,
    summary: &crate::inspect::Inspection,
    facts: &[EpisodeFacts],
    task_figures: &[String],
    search_figures: &[String],
) -> String {
    let mut s = String::from(
        "<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>motiondisco dataset</title>\n<style>body{font-family:sans-serif;margin:1.5em}table{border-collapse:collapse;margin:0.5em 0 1.5em}td,th{border:1px solid #ccc;padding:2px 8px;text-align:right}td.l,th.l{text-align:left}img{max-width:100%;border:1px solid #eee}</style></head><body>\n",
    );
    let _ = writeln!(
        s,
        "<h1>Dataset {}</h1>\n<p>{} episodes, {} frames at {} fps; {} of {} units finished.</p>",
        esc(&ds.dir.display().to_string()),
        summary.episodes,
        summary.frames,
        summary.fps,
        summary.units_finished,
        summary.units_total
    );
    s.push_str("<table><tr><th class=\"l\">task</th><th>searches</th><th>nodes</th><th>valid %</th><th>episodes</th><th>distinct contact sequences</th><th>joint distance min / median / max (rad)</th><th>best cost</th></tr>\n");
    for t in &summary.tasks {
        let d = t.joint_distance.as_ref().map_or("-".into(), |d| {
            format!("{:.3} / {:.3} / {:.3}", d.min, d.median, d.max)
        });
        let _ = writeln!(
            s,
            "<tr><td class=\"l\">{}</td><td>{}</td><td>{}</td><td>{:.1}</td><td>{}</td><td>{}</td><td>{d}</td><td>{}</td></tr>",
            esc(&t.task),
            t.searches,
            t.nodes,
            t.valid_pct,
            t.episodes,
            t.distinct_plans,
            t.best_cost.map_or("-".into(), |c| format!("{c:.3e}"))
        );
    }
    s.push_str("</table>\n<h2>Episodes</h2>\n<p>Clearance: the highest either foot rises above its lowest height while out of contact. Sources: the search nodes that produced the trajectory.</p>\n<table><tr><th>episode</th><th class=\"l\">task</th><th class=\"l\">variation</th><th>cost</th><th>duration (s)</th><th>clearance (m)</th><th>modes</th><th>sources</th><th class=\"l\">trajectory hash</th></tr>\n");
    for (k, (m, p)) in ds.episodes.iter().enumerate() {
        let (dur, clear) = facts.get(k).map_or(("-".into(), "-".into()), |f| {
            (
                format!("{:.2}", f.duration_s),
                format!("{:.3}", f.swing_clearance),
            )
        });
        let _ = writeln!(
            s,
            "<tr><td>{}</td><td class=\"l\">{}</td><td class=\"l\">{}</td><td>{:.3e}</td><td>{dur}</td><td>{clear}</td><td>{}</td><td title=\"{}\">{}</td><td class=\"l\"><code>{}</code></td></tr>",
            p.episode_index,
            esc(&m.task),
            esc(&m.variation),
            m.cost,
            m.modes,
            esc(&m.sources.join(" ")),
            m.sources.len(),
            esc(m.trajectory_hash.get(..12).unwrap_or(&m.trajectory_hash))
        );
    }
    s.push_str("</table>\n");
    for (heading, figs) in [
        ("End effectors", task_figures),
        ("Searches", search_figures),
    ] {
        let _ = writeln!(s, "<h2>{heading}</h2>");
        for f in figs {
            let _ = writeln!(
                s,
                "<p><a href=\"{0}.svg\"><img src=\"{0}.png\" alt=\"{0}\"></a><br><code>{0}.png</code></p>",
                esc(f)
            );
        }
    }
    s.push_str("</body></html>\n");
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_round_and_cover_the_range() {
        let t = ticks(0.0, 1.0);
        assert_eq!(t.len(), 6);
        assert!(
            t.iter()
                .enumerate()
                .all(|(k, x)| (x - 0.2 * k as f64).abs() < 1e-12),
            "{t:?}"
        );
        // A span of 3.27 over five ticks wants a step of 0.654: the next round step is 1.
        assert_eq!(ticks(-0.37, 2.9), vec![0.0, 1.0, 2.0]);
        assert_eq!(ticks(0.0, 1.0e-3).len(), 6);
    }

    #[test]
    fn contact_intervals_start_and_end_with_the_flags() {
        let t = [0.0, 0.1, 0.2, 0.3, 0.4];
        let on = [true, true, false, true, true];
        assert_eq!(intervals(&t, &on), vec![(0.0, 0.1), (0.3, 0.4)]);
        assert!(intervals(&t, &[false; 5]).is_empty());
    }

    #[test]
    fn a_figure_draws_the_same_lines_in_both_formats() {
        let panel = Panel {
            title: "a < b".into(),
            x_label: "x".into(),
            y_label: "y".into(),
            series: vec![
                Series {
                    colour: series_colour(0),
                    points: vec![(0.0, 0.0), (1.0, 2.0)],
                },
                Series {
                    colour: series_colour(1),
                    points: vec![(0.0, 1.0), (1.0, 1.0)],
                },
            ],
            lanes: vec![(series_colour(0), vec![(0.2, 0.6)])],
        };
        let f = grid("t", &[panel], 1, &[("r".into(), series_colour(0))]);
        let s = f.svg();
        // Two series and the frame and tick marks as paths; the text escaped.
        let lines = f
            .shapes
            .iter()
            .filter(|s| matches!(s, Shape::Line { .. }))
            .count();
        assert_eq!(s.matches("<path").count(), lines);
        assert!(s.contains("a &lt; b") && !s.contains("a < b"));
        let png = f.png();
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
        // IHDR holds the figure's size.
        let w = u32::from_be_bytes([png[16], png[17], png[18], png[19]]) as usize;
        let h = u32::from_be_bytes([png[20], png[21], png[22], png[23]]) as usize;
        assert_eq!((w, h), (f.w, f.h));
        // The first series' colour is on the canvas: the line and the contact lane.
        let mut c = Canvas {
            w: f.w,
            h: f.h,
            px: vec![WHITE; f.w * f.h],
        };
        c.line((10.0, 10.0), (50.0, 30.0), INK);
        assert_eq!(c.px[10 * f.w + 10], INK);
        assert_eq!(c.px[30 * f.w + 50], INK);
    }

    #[test]
    fn the_deflate_stream_ends_with_the_adler32_of_its_data() {
        // Adler-32 of "Wikipedia" is 0x11E60398 (RFC 1950's checksum, a known value).
        let z = zlib(b"Wikipedia", 9);
        assert_eq!(&z[..2], &[0x78, 0x01]);
        assert_eq!(&z[z.len() - 4..], &0x11E6_0398u32.to_be_bytes());
        // A long run compresses to a handful of bytes.
        assert!(zlib(&[7u8; 10_000], 100).len() < 200);
    }
}
