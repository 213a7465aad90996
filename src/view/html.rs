//! The page: three.js, the viewer script and the scene in one HTML file.

/// three.js 0.187.0 and its orbit controls and mesh loaders, bundled by `vendor/build.sh`.
const THREE_JS: &str = include_str!("vendor/three.min.js");
/// three.js's MIT licence, which goes with every copy.
const THREE_LICENSE: &str = include_str!("vendor/LICENSE-three.txt");
const VIEWER_JS: &str = include_str!("page/viewer.js");
const VIEWER_CSS: &str = include_str!("page/viewer.css");

/// Text made safe for HTML character data and attribute values.
pub(crate) fn escape_html(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            _ => out.push(c),
        }
    }
    out
}

/// JSON made safe inside a `<script>` element: `<` only occurs in JSON strings, where `\u003c`
/// means the same, so no `</script>` or `<!--` can end the element early.
fn escape_script_json(json: &str) -> String {
    json.replace('<', "\\u003c")
}

/// The page for a scene already encoded as JSON.
pub(crate) fn page(title: &str, scene_json: &str) -> String {
    let licence = THREE_LICENSE.replace("*/", "* /");
    format!(
        "<!doctype html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n\
         <meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n\
         <meta name=\"generator\" content=\"bodyschema {version}\">\n\
         <link rel=\"icon\" href=\"data:,\">\n\
         <title>{title}</title>\n<style>\n{VIEWER_CSS}</style>\n</head>\n<body>\n\
         <canvas id=\"view\"></canvas>\n\
         <script type=\"application/json\" id=\"scene\">{scene}</script>\n\
         <script>\n/* three.js 0.187.0 (https://threejs.org), bundled from npm.\n{licence}*/\n\
         {THREE_JS}\n</script>\n<script>\n{VIEWER_JS}</script>\n</body>\n</html>\n",
        version = env!("CARGO_PKG_VERSION"),
        title = escape_html(title),
        scene = escape_script_json(scene_json),
    )
}

/// One entry of an index page.
pub struct IndexEntry {
    /// The link, relative to the index.
    pub href: String,
    /// The entry's title.
    pub title: String,
    /// What it shows.
    pub description: String,
}

/// A plain page of links (no script): the demo's index of its views and figures.
pub fn index(title: &str, intro: &str, entries: &[IndexEntry]) -> String {
    let items: String = entries
        .iter()
        .map(|e| {
            format!(
                "<li><a href=\"{}\">{}</a><br>{}</li>\n",
                escape_html(&e.href),
                escape_html(&e.title),
                escape_html(&e.description)
            )
        })
        .collect();
    format!(
        "<!doctype html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n\
         <title>{t}</title>\n<style>body {{ font: 15px/1.5 system-ui, sans-serif; max-width: \
         46em; margin: 2em auto; padding: 0 1em; }} li {{ margin: 0.8em 0; }}</style>\n</head>\n\
         <body>\n<h1>{t}</h1>\n<p>{intro}</p>\n<ul>\n{items}</ul>\n</body>\n</html>\n",
        t = escape_html(title),
        intro = escape_html(intro),
    )
}
