//! One self-contained HTML page (the `report.html` of an output directory): escaping, sections,
//! key–value and data tables, preformatted text, inline SVG figures and relative links. The page
//! carries its style and its one script (table sorting) inline and names no URL, so it opens from
//! disk with no network; knows nothing of studies.

/// `text` with the five characters HTML gives meaning to replaced by entities.
pub fn escape(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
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

/// An SVG file's text made fit to sit inside HTML: the XML declaration and the namespace
/// attributes go (HTML's parser puts `<svg>` in its namespace itself, and the page is to name no
/// URL at all), and the figure scales down with the window instead of overflowing it.
pub fn inline_svg(svg: &str) -> String {
    let body = match svg.find("<svg") {
        Some(i) => &svg[i..],
        None => svg,
    };
    let body = body
        .replacen(" xmlns=\"http://www.w3.org/2000/svg\"", "", 1)
        .replacen(" xmlns:xlink=\"http://www.w3.org/1999/xlink\"", "", 1);
    body.replacen("<svg", "<svg class=\"figure\"", 1)
}

/// A number as a report shows it: up to `sig` significant digits, no trailing zeros, "–" for
/// a missing (NaN) value and a proper minus sign.
pub fn number(v: f64, sig: usize) -> String {
    if v.is_nan() {
        return "–".into();
    }
    if v.is_infinite() {
        return if v > 0.0 {
            "∞".into()
        } else {
            "−∞".into()
        };
    }
    if v == 0.0 {
        return "0".into();
    }
    let mag = v.abs().log10().floor() as i32;
    let s = if !(-4..=6).contains(&mag) {
        let s = format!("{:.*e}", sig.saturating_sub(1), v);
        match s.split_once('e') {
            Some((m, e)) if m.contains('.') => {
                format!("{}e{e}", m.trim_end_matches('0').trim_end_matches('.'))
            }
            _ => s,
        }
    } else {
        let decimals = (sig as i32 - 1 - mag).max(0) as usize;
        let s = format!("{v:.decimals$}");
        if s.contains('.') {
            s.trim_end_matches('0').trim_end_matches('.').to_string()
        } else {
            s
        }
    };
    s.replace('-', "−")
}

/// A Unix time as `YYYY-MM-DD HH:MM:SS UTC` (the civil calendar from days since 1970, Howard
/// Hinnant's algorithm), so the report needs no time-zone database.
pub fn utc(unix_s: u64) -> String {
    let days = (unix_s / 86_400) as i64;
    let secs = unix_s % 86_400;
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}-{m:02}-{d:02} {:02}:{:02}:{:02} UTC",
        secs / 3600,
        secs / 60 % 60,
        secs % 60
    )
}

/// A page being assembled; [`Page::finish`] gives the document.
pub struct Page {
    title: String,
    body: String,
    toc: Vec<(String, String)>,
}

impl Page {
    pub fn new(title: &str) -> Page {
        Page {
            title: title.to_string(),
            body: String::new(),
            toc: Vec::new(),
        }
    }

    /// A section heading with an anchor, listed in the contents at the top.
    pub fn section(&mut self, id: &str, heading: &str) {
        self.toc.push((id.to_string(), heading.to_string()));
        self.body.push_str(&format!(
            "<h2 id=\"{}\">{}</h2>\n",
            escape(id),
            escape(heading)
        ));
    }

    pub fn subheading(&mut self, text: &str) {
        self.body.push_str(&format!("<h3>{}</h3>\n", escape(text)));
    }

    pub fn paragraph(&mut self, text: &str) {
        self.body.push_str(&format!("<p>{}</p>\n", escape(text)));
    }

    /// A paragraph with a class (`warn`, `bad`, `ok`, `note`) for its colour.
    pub fn note(&mut self, class: &str, text: &str) {
        self.body.push_str(&format!(
            "<p class=\"{}\">{}</p>\n",
            escape(class),
            escape(text)
        ));
    }

    /// Markup built elsewhere (an SVG written by [`crate::output::report_svg`], say); the caller
    /// answers for it being well-formed and escaped.
    pub fn raw(&mut self, html: &str) {
        self.body.push_str(html);
        self.body.push('\n');
    }

    /// A two-column table of named values; each `id` becomes the row's `data-key`, so a test or
    /// a script finds a field without reading the layout.
    pub fn key_values(&mut self, rows: &[(&str, &str, String)]) {
        self.body.push_str("<table class=\"kv\">\n");
        for (key, label, value) in rows {
            self.body.push_str(&format!(
                "<tr data-key=\"{}\"><th>{}</th><td>{}</td></tr>\n",
                escape(key),
                escape(label),
                escape(value)
            ));
        }
        self.body.push_str("</table>\n");
    }

    /// A data table; `sortable` lets a click on a header sort by that column (numbers as
    /// numbers). A row's class (`unsettled`, `diverged`, …) colours it.
    pub fn table(
        &mut self,
        id: &str,
        headers: &[String],
        rows: &[(String, Vec<String>)],
        sortable: bool,
    ) {
        self.body.push_str(&format!(
            "<div class=\"scroll\"><table id=\"{}\" class=\"data{}\">\n<thead><tr>",
            escape(id),
            if sortable { " sortable" } else { "" }
        ));
        for h in headers {
            self.body.push_str(&format!("<th>{}</th>", escape(h)));
        }
        self.body.push_str("</tr></thead>\n<tbody>\n");
        for (class, cells) in rows {
            if class.is_empty() {
                self.body.push_str("<tr>");
            } else {
                self.body
                    .push_str(&format!("<tr class=\"{}\">", escape(class)));
            }
            for c in cells {
                self.body.push_str(&format!("<td>{}</td>", escape(c)));
            }
            self.body.push_str("</tr>\n");
        }
        self.body.push_str("</tbody></table></div>\n");
    }

    /// `text` as it is. The newline after `<pre>` is there because HTML drops the first one, so
    /// a text that starts with a newline keeps it.
    pub fn preformatted(&mut self, id: &str, text: &str) {
        self.body.push_str(&format!(
            "<pre id=\"{}\">\n{}</pre>\n",
            escape(id),
            escape(text)
        ));
    }

    /// An inline SVG figure with a caption naming its source file (`source` relative to the
    /// page, linked when it is a file of the directory).
    pub fn figure(&mut self, svg: &str, caption: &str, source: Option<&str>) {
        self.body.push_str("<figure");
        if let Some(s) = source {
            self.body
                .push_str(&format!(" data-source=\"{}\"", escape(s)));
        }
        self.body.push_str(">\n");
        self.body.push_str(svg);
        self.body.push_str("\n<figcaption>");
        self.body.push_str(&escape(caption));
        if let Some(s) = source {
            self.body.push_str(&format!(
                " (<a href=\"{}\">{}</a>)",
                escape(&relative_href(s)),
                escape(s)
            ));
        }
        self.body.push_str("</figcaption>\n</figure>\n");
    }

    /// A list of links to files of the directory (paths relative to the page).
    pub fn file_links(&mut self, files: &[(String, String)]) {
        self.body.push_str("<ul class=\"files\">\n");
        for (path, what) in files {
            self.body.push_str(&format!(
                "<li><a href=\"{}\">{}</a> — {}</li>\n",
                escape(&relative_href(path)),
                escape(path),
                escape(what)
            ));
        }
        self.body.push_str("</ul>\n");
    }

    /// CSV text as a sortable table: numbers shown to six significant digits (the file keeps
    /// every digit), each row's class taken from the column `class_column` when there is one
    /// (so `status` colours unsettled and diverged rows). Returns the number of rows.
    pub fn csv_table(
        &mut self,
        id: &str,
        csv_text: &str,
        class_column: Option<&str>,
    ) -> Result<usize, csv::Error> {
        let mut r = csv::ReaderBuilder::new()
            .comment(Some(b'#'))
            .from_reader(csv_text.as_bytes());
        let headers: Vec<String> = r.headers()?.iter().map(str::to_string).collect();
        let class_at = class_column.and_then(|c| headers.iter().position(|h| h == c));
        let mut rows = Vec::new();
        for rec in r.records() {
            let rec = rec?;
            let class = class_at.and_then(|i| rec.get(i)).unwrap_or("").to_string();
            let cells = rec
                .iter()
                .map(|c| match c.parse::<f64>() {
                    Ok(v) if c.contains('.') || c.contains('e') || c.contains("NaN") => {
                        number(v, 6)
                    }
                    _ => c.to_string(),
                })
                .collect();
            rows.push((class, cells));
        }
        let n = rows.len();
        self.table(id, &headers, &rows, true);
        Ok(n)
    }

    /// Every `*.svg` in `dir/sub`, inline, sorted by name, each captioned by `caption(name)` and
    /// linked to its file and its PNG twin when there is one. Returns the paths embedded
    /// (relative to `dir`); a missing folder embeds nothing.
    pub fn svg_files(
        &mut self,
        dir: &std::path::Path,
        sub: &str,
        caption: impl Fn(&str) -> String,
    ) -> std::io::Result<Vec<String>> {
        Ok(self.svg_files_within(dir, sub, caption, usize::MAX)?.0)
    }

    /// [`Page::svg_files`] inlining figures, in name order, only while their text stays within
    /// `budget` bytes: returns the inlined files and those left to a link (the caller says so).
    pub fn svg_files_within(
        &mut self,
        dir: &std::path::Path,
        sub: &str,
        caption: impl Fn(&str) -> String,
        budget: usize,
    ) -> std::io::Result<(Vec<String>, Vec<String>)> {
        let mut names: Vec<String> = match std::fs::read_dir(dir.join(sub)) {
            Ok(rd) => rd
                .filter_map(|e| e.ok())
                .filter(|e| e.file_type().is_ok_and(|t| t.is_file()))
                .filter_map(|e| e.file_name().to_str().map(str::to_string))
                .filter(|n| n.ends_with(".svg") && !n.starts_with('.') && !n.contains(".partial-"))
                .collect(),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Vec::new(),
            Err(e) => return Err(e),
        };
        names.sort();
        let (mut out, mut linked, mut used) = (Vec::new(), Vec::new(), 0usize);
        for n in names {
            let rel = format!("{sub}/{n}");
            let len = std::fs::metadata(dir.join(&rel))?.len() as usize;
            if used.saturating_add(len) > budget {
                linked.push(rel);
                continue;
            }
            used += len;
            let text = std::fs::read_to_string(dir.join(&rel))?;
            self.figure(&inline_svg(&text), &caption(&n), Some(&rel));
            out.push(rel);
        }
        Ok((out, linked))
    }

    /// The document: head with the inline style, the contents, the body, the sorting script.
    pub fn finish(self) -> String {
        let mut out = String::with_capacity(self.body.len() + 8192);
        out.push_str("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n");
        out.push_str("<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n");
        out.push_str(&format!("<title>{}</title>\n", escape(&self.title)));
        out.push_str("<style>\n");
        out.push_str(STYLE);
        out.push_str("</style>\n</head>\n<body>\n");
        out.push_str(&format!("<h1>{}</h1>\n", escape(&self.title)));
        if !self.toc.is_empty() {
            out.push_str("<nav><ul>");
            for (id, heading) in &self.toc {
                out.push_str(&format!(
                    "<li><a href=\"#{}\">{}</a></li>",
                    escape(id),
                    escape(heading)
                ));
            }
            out.push_str("</ul></nav>\n");
        }
        out.push_str(&self.body);
        out.push_str("<script>\n");
        out.push_str(SORT_SCRIPT);
        out.push_str("</script>\n</body>\n</html>\n");
        out
    }
}

/// A relative path as an `href`: percent-encoding the few characters a file name may hold that
/// would end or redirect the reference (`%`, `#`, `?`, space, quotes), and a leading `./` so a
/// name with a colon is never read as a scheme.
fn relative_href(path: &str) -> String {
    let mut out = String::from("./");
    for c in path.chars() {
        match c {
            '%' => out.push_str("%25"),
            '#' => out.push_str("%23"),
            '?' => out.push_str("%3F"),
            ' ' => out.push_str("%20"),
            '"' => out.push_str("%22"),
            '\'' => out.push_str("%27"),
            c => out.push(c),
        }
    }
    out
}

const STYLE: &str = r#"body { font-family: system-ui, -apple-system, "Segoe UI", "DejaVu Sans", sans-serif; margin: 1.5em auto; max-width: 1200px; padding: 0 1em; color: #1b1b1b; line-height: 1.4; }
h1 { font-size: 1.6em; margin-bottom: 0.2em; }
h2 { font-size: 1.25em; border-bottom: 1px solid #ccc; padding-bottom: 0.15em; margin-top: 1.6em; }
h3 { font-size: 1.05em; margin-bottom: 0.3em; }
nav ul { list-style: none; padding: 0; margin: 0.3em 0 1em; display: flex; flex-wrap: wrap; gap: 0.3em 1.2em; }
a { color: #1f5fa8; }
table { border-collapse: collapse; font-size: 0.9em; }
table.kv th { text-align: left; font-weight: 600; padding: 0.15em 1.2em 0.15em 0; vertical-align: top; white-space: nowrap; }
table.kv td { padding: 0.15em 0; }
table.data th, table.data td { border: 1px solid #ddd; padding: 0.2em 0.5em; text-align: right; white-space: nowrap; }
table.data th { background: #f3f3f3; position: sticky; top: 0; }
table.sortable th { cursor: pointer; user-select: none; }
table.sortable th[data-dir="asc"]::after { content: " ▲"; }
table.sortable th[data-dir="desc"]::after { content: " ▼"; }
tr.unsettled td { background: #fff4d6; }
tr.diverged td, tr.not-unique td { background: #fde0e0; }
.scroll { max-height: 32em; overflow: auto; border: 1px solid #eee; }
pre { background: #f6f6f6; padding: 0.6em 0.8em; overflow: auto; font-size: 0.85em; }
p.ok { color: #1d6b2a; font-weight: 600; }
p.warn { color: #8a5a00; font-weight: 600; }
p.bad { color: #a11; font-weight: 600; }
p.note { color: #555; font-size: 0.9em; }
figure { margin: 1em 0; }
svg.figure { max-width: 100%; height: auto; display: block; }
figcaption { color: #444; font-size: 0.9em; }
ul.files { columns: 2; }
"#;

/// Click a header of a `table.sortable` to sort its rows by that column, again to reverse; cells
/// that read as numbers (a "−" minus included) sort as numbers, missing ones last.
const SORT_SCRIPT: &str = r#"document.querySelectorAll("table.sortable").forEach(function (table) {
  var heads = table.tHead.rows[0].cells;
  Array.prototype.forEach.call(heads, function (th, col) {
    th.addEventListener("click", function () {
      var asc = th.getAttribute("data-dir") !== "asc";
      Array.prototype.forEach.call(heads, function (h) { h.removeAttribute("data-dir"); });
      th.setAttribute("data-dir", asc ? "asc" : "desc");
      var body = table.tBodies[0];
      var rows = Array.prototype.slice.call(body.rows);
      var key = function (row) {
        var t = row.cells[col].textContent.replace("\u2212", "-").trim();
        var v = parseFloat(t);
        return isNaN(v) || !/^[-+0-9.eE]+$/.test(t) ? t : v;
      };
      rows.sort(function (a, b) {
        var x = key(a), y = key(b), r;
        if (typeof x === "number" && typeof y === "number") r = x - y;
        else if (typeof x === "number") r = -1;
        else if (typeof y === "number") r = 1;
        else r = x < y ? -1 : x > y ? 1 : 0;
        return asc ? r : -r;
      });
      rows.forEach(function (r) { body.appendChild(r); });
    });
  });
});
"#;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn markup_characters_are_escaped() {
        assert_eq!(
            escape("a<b & \"c\" 'd'>"),
            "a&lt;b &amp; &quot;c&quot; &#39;d&#39;&gt;"
        );
    }

    #[test]
    fn numbers_read_as_a_person_writes_them() {
        assert_eq!(number(137.25, 6), "137.25");
        assert_eq!(number(-0.0561234, 3), "−0.0561");
        assert_eq!(number(f64::NAN, 3), "–");
        assert_eq!(number(20.0, 4), "20");
        assert_eq!(number(1.5e-7, 2), "1.5e−7");
        assert_eq!(number(1e-5, 8), "1e−5");
        assert_eq!(number(0.0, 3), "0");
    }

    #[test]
    fn an_inlined_svg_names_no_namespace_url_and_scales() {
        let svg = "<?xml version=\"1.0\"?>\n<svg width=\"10\" xmlns=\"http://www.w3.org/2000/svg\"><rect/></svg>";
        assert_eq!(
            inline_svg(svg),
            "<svg class=\"figure\" width=\"10\"><rect/></svg>"
        );
    }

    #[test]
    fn unix_times_read_as_utc_dates() {
        assert_eq!(utc(0), "1970-01-01 00:00:00 UTC");
        assert_eq!(utc(951_782_400), "2000-02-29 00:00:00 UTC");
        assert_eq!(utc(1_797_282_022), "2026-12-14 21:00:22 UTC");
    }

    #[test]
    fn a_csv_becomes_a_table_with_status_classes() {
        let mut p = Page::new("t");
        let n = p
            .csv_table(
                "pts",
                "a,status\n0.123456789,ok\n1,diverged\n",
                Some("status"),
            )
            .unwrap();
        assert_eq!(n, 2);
        let html = p.finish();
        assert!(html.contains("<tr class=\"ok\"><td>0.123457</td><td>ok</td></tr>"));
        assert!(html.contains("<tr class=\"diverged\"><td>1</td>"));
    }

    #[test]
    fn links_stay_relative_and_whole() {
        assert_eq!(relative_href("plots/a b#1.svg"), "./plots/a%20b%231.svg");
        assert_eq!(relative_href("c:d.csv"), "./c:d.csv");
    }

    #[test]
    fn a_page_has_its_style_and_script_inline() {
        let mut p = Page::new("t <1>");
        p.section("s", "Section");
        p.table(
            "x",
            &["a".into()],
            &[("diverged".into(), vec!["1".into()])],
            true,
        );
        let html = p.finish();
        assert!(html.starts_with("<!DOCTYPE html>"));
        assert!(html.contains("<title>t &lt;1&gt;</title>"));
        assert!(html.contains("<tr class=\"diverged\"><td>1</td></tr>"));
        assert!(!html.contains("<link") && !html.contains("src="));
    }
}
