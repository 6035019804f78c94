//! The page templates of `web/templates/`, embedded at build time and rendered with
//! minijinja (HTML autoescaping on: everything from the database is escaped).

use minijinja::Environment;
use serde::Serialize;

use super::AppError;

/// Every template, by name, as embedded.
#[rustfmt::skip]
const TEMPLATES: &[(&str, &str)] = &[
    ("layout.html", include_str!("../../web/templates/layout.html")),
    ("macros.html", include_str!("../../web/templates/macros.html")),
    ("index.html", include_str!("../../web/templates/index.html")),
    ("devices.html", include_str!("../../web/templates/devices.html")),
    ("device.html", include_str!("../../web/templates/device.html")),
    ("noise.html", include_str!("../../web/templates/noise.html")),
    ("login.html", include_str!("../../web/templates/login.html")),
    ("panel.html", include_str!("../../web/templates/panel.html")),
    ("block.svg", include_str!("../../web/templates/block.svg")),
    ("run.html", include_str!("../../web/templates/run.html")),
    ("compare.html", include_str!("../../web/templates/compare.html")),
    ("certificate.html", include_str!("../../web/templates/certificate.html")),
];

/// The loaded templates; built once per server ([`super::AppState`]).
#[derive(Debug)]
pub struct Templates {
    env: Environment<'static>,
}

impl Templates {
    /// Loads every embedded template; a syntax error in one is a build defect, caught by
    /// the unit test below.
    pub fn load() -> Result<Self, minijinja::Error> {
        let mut env = Environment::new();
        // Pages and drawings alike are escaped as markup.
        env.set_auto_escape_callback(|name| {
            if name.ends_with(".html") || name.ends_with(".svg") {
                minijinja::AutoEscape::Html
            } else {
                minijinja::AutoEscape::None
            }
        });
        for (name, source) in TEMPLATES {
            env.add_template(name, source)?;
        }
        Ok(Self { env })
    }

    /// Renders template `name` with `context`.
    pub fn render(&self, name: &str, context: impl Serialize) -> Result<String, AppError> {
        self.env
            .get_template(name)
            .and_then(|t| t.render(minijinja::value::Serde(context)))
            .map_err(|e| AppError::Template(format!("rendering {name}: {e:#}")))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_template_loads_and_escapes() {
        let templates = Templates::load().expect("templates");
        let html = templates
            .render(
                "devices.html",
                serde_json::json!({ "q": "<script>", "devices": [] }),
            )
            .expect("render");
        assert!(html.contains("&lt;script&gt;"), "{html}");
        assert!(!html.contains("<script>"), "{html}");
    }

    #[test]
    fn the_noise_page_renders() {
        let templates = Templates::load().expect("templates");
        let context = serde_json::json!({
            "run_id": 3,
            "serial": "SB-1",
            "channels": [{ "name": "gz", "terms": [{ "term": "N", "value": "1e-6", "u": "1e-8", "unit": "V/√Hz" }] }],
        });
        let html = templates.render("noise.html", context).expect("render");
        assert!(html.contains("/runs/3/allan/gz.svg"), "{html}");
    }
}
