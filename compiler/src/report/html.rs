//! `--html FILE`: the report as one self-contained page — no network access, no other file: the
//! style, the sorting script and the figures (inline SVG) are in it. The per-layer table sorts by
//! any column (click its header); below it the notes, the figures and the whole text report
//! (the plan summary: budgets, code, totals).

use std::fmt::Write as _;

use super::{LayerRow, Report, thousands};

/// Text safe inside HTML elements and attribute values.
fn escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            c => out.push(c),
        }
    }
    out
}

/// One cell: the text shown and the value it sorts by (numbers numerically).
enum Cell {
    Text(String),
    Number(f64, String),
}

const STYLE: &str = "body{font:14px/1.4 system-ui,sans-serif;margin:1.5em auto;max-width:1400px;padding:0 1em;color:#222}\
table{border-collapse:collapse;width:100%;font-variant-numeric:tabular-nums}\
th,td{border-bottom:1px solid #ddd;padding:3px 6px;text-align:right;white-space:nowrap}\
th{background:#f3f3f3;cursor:pointer;position:sticky;top:0}th:hover{background:#e4e4e4}\
td.t,th.t{text-align:left}tr:hover td{background:#fafae0}\
figure{margin:1.5em 0}figure svg{max-width:100%;height:auto;border:1px solid #eee}\
pre{background:#f7f7f7;padding:1em;overflow-x:auto;font-size:12px}.note{color:#555}";

/// Sorts the table by the clicked column (again: the other way); `#sort=K` in the address sorts
/// by column K on load (a link to a sorted table); marks the page ready with the number of rows,
/// which the browser test reads.
const SCRIPT: &str = "(function(){var t=document.getElementById('layers'),b=t.tBodies[0];\
var hs=t.tHead.rows[0].cells;for(var i=0;i<hs.length;i++){(function(k){hs[k].addEventListener('click',function(){\
var up=hs[k].dataset.dir!=='up';for(var j=0;j<hs.length;j++){delete hs[j].dataset.dir;}hs[k].dataset.dir=up?'up':'down';\
var rows=Array.prototype.slice.call(b.rows);rows.sort(function(x,y){var a=x.cells[k].dataset.v,c=y.cells[k].dataset.v;\
var n=(a!==undefined&&c!==undefined)?(parseFloat(a)-parseFloat(c)):x.cells[k].textContent.localeCompare(y.cells[k].textContent);\
return up?n:-n;});rows.forEach(function(r){b.appendChild(r);});});})(i);}\
var m=/^#sort=(\\d+)$/.exec(location.hash);if(m&&hs[+m[1]]){hs[+m[1]].click();}\
document.body.dataset.ready=String(b.rows.length);})();";

/// A layer's row as (column header, cell): the headers come from the same list as the cells.
fn cells(l: &LayerRow) -> Vec<(&'static str, Cell)> {
    let num = |v: f64, shown: String| Cell::Number(v, shown);
    let int = |v: u64| Cell::Number(v as f64, thousands(v));
    let mut c = vec![
        ("layer", Cell::Text(l.name.clone())),
        ("op", Cell::Text(l.op.clone())),
        ("MACs", int(l.macs)),
        ("params", int(l.params)),
    ];
    match &l.deploy {
        Some(d) => {
            let wait = d.dma_wait_cycles + d.udma_wait_cycles;
            let share = if d.cycles > 0 { 100.0 * wait as f64 / d.cycles as f64 } else { 0.0 };
            c.extend([
                ("#", num(d.index as f64, d.index.to_string())),
                ("tile HxWxC", Cell::Text(format!("{}x{}x{}", d.tile[0], d.tile[1], d.tile[2]))),
                ("tiles", int(u64::from(d.tiles))),
                ("cores", int(u64::from(d.cores))),
                ("in/out", Cell::Text(format!("{}/{}", d.input_dtype, d.output_dtype))),
                ("L1 B", int(d.l1_bytes)),
                ("L2 in use B", int(d.l2_resident.total)),
                ("live act B", int(d.live_activation_bytes)),
                ("cycles", int(d.cycles)),
                ("% frame", num(d.frame_percent, format!("{:.1}", d.frame_percent))),
                ("ms", num(d.latency_ms, format!("{:.3}", d.latency_ms))),
                ("MAC/cycle", num(d.mac_per_cycle, format!("{:.2}", d.mac_per_cycle))),
                ("limit", Cell::Text(d.bound.to_string())),
                ("% waiting", num(share, format!("{share:.0}"))),
                ("energy µJ", num(d.energy_uj, format!("{:.1}", d.energy_uj))),
            ]);
        }
        None => c.push(("act bytes", int(l.activation_bytes))),
    }
    c
}

/// The page: `text` is the text report (its plan summary is shown whole), `figures` the SVGs by
/// name.
pub fn render(r: &Report, text: &str, figures: &[(&str, String)]) -> String {
    let rows: Vec<(&str, Vec<(&str, Cell)>)> = r.layers.iter().map(|l| (l.name.as_str(), cells(l))).collect();
    // Every row has the first one's columns (all deployed, or a float model's all not).
    let headers: Vec<&str> = rows.first().map(|(_, c)| c.iter().map(|(h, _)| *h).collect()).unwrap_or_default();
    let mut out = String::new();
    let title = escape(&format!("{} on {}", r.model, r.target));
    let _ = write!(
        out,
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">\
         <meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\
         <title>{title}</title><style>{STYLE}</style></head>\n<body>\n<h1>{title}</h1>\n<p class=\"note\">{}",
        escape(r.tool)
    );
    if let Some(f) = &r.model_file {
        let _ = write!(out, " · {} ({} B, sha256 {})", escape(&f.path), thousands(f.bytes), escape(&f.sha256));
    }
    out.push_str("</p>\n");
    if let Some(note) = &r.note {
        let _ = writeln!(out, "<p><strong>{}</strong></p>", escape(note));
    }
    out.push_str("<table id=\"layers\"><thead><tr>");
    let text_column = |i: usize| rows.first().is_some_and(|(_, c)| matches!(c[i].1, Cell::Text(_)));
    for (i, h) in headers.iter().enumerate() {
        let class = if text_column(i) { " class=\"t\"" } else { "" };
        let _ = write!(out, "<th{class}>{}</th>", escape(h));
    }
    out.push_str("</tr></thead>\n<tbody>\n");
    for (name, row) in rows {
        let _ = write!(out, "<tr data-layer=\"{}\">", escape(name));
        for (_, c) in row {
            match c {
                Cell::Text(s) => {
                    let _ = write!(out, "<td class=\"t\">{}</td>", escape(&s));
                }
                Cell::Number(v, s) => {
                    let _ = write!(out, "<td data-v=\"{v}\">{}</td>", escape(&s));
                }
            }
        }
        out.push_str("</tr>\n");
    }
    out.push_str("</tbody></table>\n");
    if !r.notes.is_empty() {
        out.push_str("<h2>Notes</h2>\n<ul>\n");
        for n in &r.notes {
            let _ = writeln!(out, "<li>{}</li>", escape(n));
        }
        out.push_str("</ul>\n");
    }
    if !figures.is_empty() {
        out.push_str("<h2>Figures</h2>\n");
        for (name, svg) in figures {
            // plotters' SVG, inline: the page needs no other file.
            let body = svg.trim_start_matches(|c| c != '<');
            let _ = writeln!(
                out,
                "<figure id=\"{}\">{body}<figcaption>{}</figcaption></figure>",
                escape(name),
                escape(name)
            );
        }
    }
    let _ = writeln!(out, "<h2>The whole report</h2>\n<pre>{}</pre>", escape(text));
    let _ = writeln!(out, "<script>{SCRIPT}</script>\n</body></html>");
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_escaped() {
        assert_eq!(escape("<a href=\"x\">&'"), "&lt;a href=&quot;x&quot;&gt;&amp;&#39;");
    }
}
