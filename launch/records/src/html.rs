//! The pieces of a self-contained report page: escaping, the page frame with its inline
//! style sheet (no network, no script), tables, and SVG files inlined as figures.

use std::fmt::Write as _;
use std::path::Path;

/// `text` with `& < > " '` escaped, for element content and attribute values.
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

/// A number as a report prints it: 4 decimals below 1, 3 below 100, 1 above, scientific
/// below 1e-3 and from 1e6; `-` for none or not finite.
pub fn num(x: Option<f64>) -> String {
    match x {
        Some(x) if x.is_finite() => {
            if x != 0.0 && (x.abs() < 1e-3 || x.abs() >= 1e6) {
                format!("{x:.3e}")
            } else {
                let digits = if x.abs() >= 100.0 {
                    1
                } else if x.abs() >= 1.0 {
                    3
                } else {
                    4
                };
                format!("{x:.digits$}")
            }
        }
        _ => "-".to_owned(),
    }
}

const STYLE: &str = "
body { font-family: sans-serif; margin: 2em auto; max-width: 1100px; color: #222; }
h1 { font-size: 1.6em; } h2 { font-size: 1.25em; border-bottom: 1px solid #ccc; }
table { border-collapse: collapse; margin: 0.5em 0 1em; }
th, td { border: 1px solid #ccc; padding: 0.2em 0.6em; text-align: right; }
th { background: #f3f3f3; } td.l, th.l { text-align: left; }
.status-ok { color: #1a7f37; } .status-failed, .status-interrupted { color: #b42318; }
.status-recovered { color: #9a6700; }
tr.warning td { background: #fff8e1; } tr.error td { background: #fdecea; }
figure { margin: 1em 0; } figure svg { max-width: 100%; height: auto; }
figcaption { font-size: 0.9em; color: #555; }
pre { background: #f6f8fa; padding: 0.8em; overflow-x: auto; font-size: 0.85em; }
nav a { margin-right: 1em; }
";

/// The whole page: `title` and `body` (already HTML).
pub fn page(title: &str, body: &str) -> String {
    format!(
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n\
         <meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n\
         <title>{}</title>\n<style>{STYLE}</style>\n</head>\n<body>\n{body}</body>\n</html>\n",
        escape(title)
    )
}

/// A table of `head` and `rows` (cells already HTML); the first column is left-aligned.
pub fn table(head: &[&str], rows: &[Vec<String>]) -> String {
    table_with_classes(head, rows.iter().map(|r| (r.clone(), "")))
}

/// A table whose rows carry a class (`warning`, `error`, or empty).
pub fn table_with_classes<'a>(
    head: &[&str],
    rows: impl IntoIterator<Item = (Vec<String>, &'a str)>,
) -> String {
    shoal_base::text::text(|t| {
        t.push_str("<table>\n<tr>");
        for (i, h) in head.iter().enumerate() {
            let class = if i == 0 { " class=\"l\"" } else { "" };
            write!(t, "<th{class}>{}</th>", escape(h))?;
        }
        t.push_str("</tr>\n");
        for (row, class) in rows {
            if class.is_empty() {
                t.push_str("<tr>");
            } else {
                write!(t, "<tr class=\"{class}\">")?;
            }
            for (i, cell) in row.iter().enumerate() {
                let class = if i == 0 { " class=\"l\"" } else { "" };
                write!(t, "<td{class}>{cell}</td>")?;
            }
            t.push_str("</tr>\n");
        }
        t.push_str("</table>\n");
        Ok(())
    })
}

/// The SVG file at `path` as an inline `<figure>` with `caption`, or None if there is no
/// such file (a figure the run does not draw). The XML prolog is dropped: it is not allowed
/// inside HTML.
pub fn inline_svg(path: &Path, caption: &str) -> std::io::Result<Option<String>> {
    let svg = match std::fs::read_to_string(path) {
        Ok(s) => s,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(e),
    };
    let start = svg.find("<svg").unwrap_or(0);
    Ok(Some(format!(
        "<figure>\n{}\n<figcaption>{}</figcaption>\n</figure>\n",
        &svg[start..],
        escape(caption)
    )))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn markup_in_a_value_is_shown_not_obeyed() {
        assert_eq!(
            escape("<script>alert(\"x\" & 'y')</script>"),
            "&lt;script&gt;alert(&quot;x&quot; &amp; &#39;y&#39;)&lt;/script&gt;"
        );
        let t = table(&["a<b"], &[vec![escape("<i>")]]);
        assert!(t.contains("a&lt;b") && t.contains("&lt;i&gt;") && !t.contains("<i>"));
    }

    #[test]
    fn numbers_are_printed_short_and_none_is_a_dash() {
        assert_eq!(num(Some(0.012345)), "0.0123");
        assert_eq!(num(Some(12.3456)), "12.346");
        assert_eq!(num(Some(1234.56)), "1234.6");
        assert_eq!(num(Some(2.5e-5)), "2.500e-5");
        assert_eq!(num(Some(f64::NAN)), "-");
        assert_eq!(num(None), "-");
        assert_eq!(num(Some(0.0)), "0.0000");
    }

    #[test]
    fn an_svg_is_inlined_without_its_prolog_and_a_missing_one_is_none() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("f.svg");
        std::fs::write(&p, "<?xml version=\"1.0\"?>\n<svg width=\"10\"></svg>").unwrap();
        let f = inline_svg(&p, "a & b").unwrap().unwrap();
        assert!(f.starts_with("<figure>\n<svg width=\"10\">"), "{f}");
        assert!(f.contains("a &amp; b"));
        assert!(inline_svg(&dir.path().join("none.svg"), "x")
            .unwrap()
            .is_none());
    }
}
