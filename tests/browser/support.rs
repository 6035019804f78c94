//! The browser test's parts: the station (the real `strapcal` binary on a temporary SQLite
//! file, users made with `strapcal user add`), Chromium behind chromedriver, screenshots,
//! and the checks of what the browser downloads.

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use fantoccini::{Client, ClientBuilder};
use serde_json::{Value, json};

/// Every test user's password.
pub const PASSWORD: &str = "correct horse battery";

const CHROMIUM: &str = "/usr/bin/chromium";
const CHROMEDRIVER: &str = "/usr/bin/chromedriver";

/// `target/screenshots/` (made when missing).
pub fn screenshots_dir() -> PathBuf {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("target/screenshots");
    std::fs::create_dir_all(&dir).expect("target/screenshots");
    dir
}

/// Saves the browser's view as `target/screenshots/NAME.png`.
pub async fn screenshot(client: &Client, name: &str) {
    let png = client.screenshot().await.expect("screenshot");
    let path = screenshots_dir().join(format!("{name}.png"));
    std::fs::write(&path, png).expect("writing the screenshot");
    eprintln!("screenshot: {}", path.display());
}

/// Polls `check` every 50 ms until it holds; panics naming `what` after `timeout`.
pub async fn wait_until<F, Fut>(what: &str, timeout: Duration, mut check: F)
where
    F: FnMut() -> Fut,
    Fut: Future<Output = bool>,
{
    let deadline = Instant::now() + timeout;
    while !check().await {
        assert!(Instant::now() < deadline, "{what}: not within {timeout:?}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// Kills the child when dropped.
struct Process(Child);

impl Drop for Process {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// The station under test: `strapcal serve` on a loopback port.
pub struct Station {
    _dir: tempfile::TempDir,
    db: PathBuf,
    base: String,
    _server: Process,
}

fn strapcal() -> Command {
    Command::new(env!("CARGO_BIN_EXE_strapcal"))
}

impl Station {
    /// A database with vera (viewer), otto (operator) and erin (engineer), and the server on
    /// it with a quick configuration (3 stages, 1 s dwells).
    pub async fn start() -> Station {
        let dir = tempfile::tempdir().unwrap();
        let db = dir.path().join("strapcal.db");
        for (name, role) in [
            ("vera", "viewer"),
            ("otto", "operator"),
            ("erin", "engineer"),
        ] {
            let mut add = strapcal()
                .args([
                    "user",
                    "add",
                    name,
                    "--role",
                    role,
                    "--password-stdin",
                    "--db",
                ])
                .arg(&db)
                .stdin(Stdio::piped())
                .stdout(Stdio::null())
                .spawn()
                .unwrap();
            writeln!(add.stdin.take().unwrap(), "{PASSWORD}").unwrap();
            assert!(add.wait().unwrap().success(), "strapcal user add {name}");
        }
        let config = dir.path().join("station.toml");
        std::fs::write(&config, quick_config_toml()).unwrap();
        let port = free_port();
        let server = strapcal()
            .args(["serve", "--listen", &format!("127.0.0.1:{port}"), "--db"])
            .arg(&db)
            .arg("--config")
            .arg(&config)
            .stdin(Stdio::null())
            .spawn()
            .unwrap();
        let station = Station {
            _dir: dir,
            db,
            base: format!("http://127.0.0.1:{port}"),
            _server: Process(server),
        };
        let client = reqwest::Client::new();
        wait_until("strapcal serve answering", Duration::from_secs(30), || {
            let request = client.get(station.url("/")).send();
            async move { request.await.is_ok_and(|r| r.status().is_success()) }
        })
        .await;
        station
    }

    /// The absolute URL of `path`.
    pub fn url(&self, path: &str) -> String {
        format!("{}{path}", self.base)
    }

    /// A reqwest client carrying the browser's cookies.
    async fn with_cookies(&self, client: &Client) -> (reqwest::Client, String) {
        let cookies = client.get_all_cookies().await.unwrap();
        let header = cookies
            .iter()
            .map(|c| format!("{}={}", c.name(), c.value()))
            .collect::<Vec<_>>()
            .join("; ");
        (reqwest::Client::new(), header)
    }

    /// `POST path` with `body` (JSON) and the browser's cookies, no CSRF token: the status.
    pub async fn post_with_cookies(&self, client: &Client, path: &str, body: &str) -> u16 {
        let (http, cookies) = self.with_cookies(client).await;
        http.post(self.url(path))
            .header("cookie", cookies)
            .header("content-type", "application/json")
            .body(body.to_owned())
            .send()
            .await
            .unwrap()
            .status()
            .as_u16()
    }

    /// `GET path` with the browser's cookies: status, content type, body.
    pub async fn get_with_cookies(&self, client: &Client, path: &str) -> (u16, String, Vec<u8>) {
        let (http, cookies) = self.with_cookies(client).await;
        let response = http
            .get(self.url(path))
            .header("cookie", cookies)
            .send()
            .await
            .unwrap();
        let status = response.status().as_u16();
        let kind = response
            .headers()
            .get("content-type")
            .map(|v| v.to_str().unwrap().to_owned())
            .unwrap_or_default();
        (status, kind, response.bytes().await.unwrap().to_vec())
    }

    /// The database after the walk: run `passed_run` passed; `aborted_serial`'s run was
    /// stored aborted and made nothing current.
    pub async fn check_stored(&self, passed_run: i64, aborted_serial: &str) {
        let store = strapcal::storage::Store::open(&self.db).await.unwrap();
        let detail = store.run_detail(passed_run).await.unwrap().unwrap();
        assert_eq!(detail.run.status.as_str(), "passed");
        assert_eq!(detail.run.operator, "user:otto");
        let serial = strapcal_drivers::SerialNumber::parse(aborted_serial).unwrap();
        let history = store.history(&serial).await.unwrap();
        assert_eq!(history.len(), 1);
        assert_eq!(history[0].status.as_str(), "aborted");
        assert!(store.current_coefficients(&serial).await.unwrap().is_none());
    }
}

/// The quick configuration as a station file.
fn quick_config_toml() -> String {
    let mut station = strapcal::config::StationConfig::default();
    station.channels.stages = 3;
    station.channels.pilot_cycles = 5;
    station.channels.target_offset_u_v = 1e-6;
    station.channels.min_cycles = 5;
    station.channels.max_cycles = 40;
    station.sensors.dwell_s = 1.0;
    strapcal::config::Config::from_station(station)
        .expect("valid configuration")
        .toml
}

/// Installs Chromium and its driver with apt-get when they are missing and this runs as
/// root; otherwise fails saying how.
fn ensure_chromium() {
    if Path::new(CHROMIUM).exists() && Path::new(CHROMEDRIVER).exists() {
        return;
    }
    let how = "the browser tests need Debian's Chromium and its WebDriver: \
               `apt-get install -y chromium chromium-driver` (as root)";
    let is_root = Command::new("id")
        .arg("-u")
        .output()
        .is_ok_and(|o| String::from_utf8_lossy(&o.stdout).trim() == "0");
    assert!(is_root, "{how}");
    eprintln!("installing chromium and chromium-driver with apt-get");
    let installed = Command::new("sh")
        .args([
            "-c",
            "apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q chromium chromium-driver",
        ])
        .status()
        .is_ok_and(|s| s.success());
    assert!(
        installed && Path::new(CHROMEDRIVER).exists(),
        "apt-get failed; {how}"
    );
}

/// Headless Chromium behind chromedriver.
pub struct Browser {
    /// The WebDriver session.
    pub client: Client,
    _profile: tempfile::TempDir,
    _driver: Process,
}

impl Browser {
    /// Starts chromedriver on a free port and a headless Chromium session.
    pub async fn start() -> Browser {
        ensure_chromium();
        let port = free_port();
        let driver = Process(
            Command::new(CHROMEDRIVER)
                .arg(format!("--port={port}"))
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .spawn()
                .expect("chromedriver starts"),
        );
        let profile = tempfile::tempdir().unwrap();
        let capabilities = json!({
            "goog:chromeOptions": {
                "binary": CHROMIUM,
                "args": [
                    "--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                    "--disable-quic", "--no-first-run", "--disable-background-networking",
                    "--disable-component-update", "--disable-sync", "--window-size=1280,1100",
                    format!("--user-data-dir={}", profile.path().display()),
                ]
            }
        });
        let Value::Object(capabilities) = capabilities else {
            unreachable!()
        };
        let url = format!("http://127.0.0.1:{port}");
        let deadline = Instant::now() + Duration::from_secs(30);
        let client = loop {
            let connector = hyper_util::client::legacy::connect::HttpConnector::new();
            match ClientBuilder::new(connector)
                .capabilities(capabilities.clone())
                .connect(&url)
                .await
            {
                Ok(client) => break client,
                Err(e) if Instant::now() < deadline => {
                    eprintln!("chromedriver not ready: {e}");
                    tokio::time::sleep(Duration::from_millis(200)).await;
                }
                Err(e) => panic!("no WebDriver session from {CHROMEDRIVER}: {e}"),
            }
        };
        Browser {
            client,
            _profile: profile,
            _driver: driver,
        }
    }

    /// Ends the session.
    pub async fn close(self) {
        let _ = self.client.clone().close().await;
    }
}

/// Writes and prints the median and p99 of `latency_ms` (sample at the station → figures
/// on the page).
pub fn report_latency(latency_ms: &[f64]) {
    assert!(
        latency_ms.len() >= 10,
        "too few live updates: {}",
        latency_ms.len()
    );
    let mut sorted = latency_ms.to_vec();
    sorted.sort_by(f64::total_cmp);
    let at = |q: f64| sorted[((sorted.len() - 1) as f64 * q).round() as usize];
    let report = json!({
        "updates": sorted.len(),
        "median_ms": at(0.5),
        "p99_ms": at(0.99),
        "max_ms": sorted[sorted.len() - 1],
    });
    eprintln!("sample → browser latency: {report}");
    std::fs::write(screenshots_dir().join("latency.json"), report.to_string()).unwrap();
}

/// Downloads run `run_id`'s certificate PDF as the browser's user and checks it: pdftoppm
/// renders it (page 1 saved as `target/screenshots/certificate.png`), pdftotext finds the
/// serial and every coefficient.
pub async fn check_certificate(client: &Client, station: &Station, run_id: i64, serial: &str) {
    let (status, kind, pdf) = station
        .get_with_cookies(client, &format!("/runs/{run_id}/certificate.pdf"))
        .await;
    assert_eq!(status, 200, "{}", String::from_utf8_lossy(&pdf));
    assert_eq!(kind, "application/pdf");
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("certificate.pdf");
    std::fs::write(&file, &pdf).unwrap();
    let poppler = "pdftoppm and pdftotext come with `apt-get install -y poppler-utils`";
    let rendered = Command::new("pdftoppm")
        .args(["-png", "-r", "80", "-f", "1", "-l", "1", "-singlefile"])
        .arg(&file)
        .arg(screenshots_dir().join("certificate"))
        .status()
        .unwrap_or_else(|e| panic!("pdftoppm: {e}; {poppler}"));
    assert!(rendered.success(), "pdftoppm renders the certificate");
    let text = Command::new("pdftotext")
        .args(["-layout"])
        .arg(&file)
        .arg("-")
        .output()
        .unwrap_or_else(|e| panic!("pdftotext: {e}; {poppler}"));
    let text = String::from_utf8_lossy(&text.stdout).into_owned();
    assert!(text.contains(serial), "the certificate names {serial}");
    let (_, _, body) = station
        .get_with_cookies(client, &format!("/api/runs/{run_id}/certificate"))
        .await;
    let certificate: Value = serde_json::from_slice(&body).expect("certificate JSON");
    let values = certificate_values(&certificate);
    assert!(
        !values.is_empty(),
        "the certificate has results: {certificate}"
    );
    for value in values {
        assert!(text.contains(&value), "the PDF shows {value:?}");
    }
}

/// The printed values of every result of a certificate's JSON.
fn certificate_values(certificate: &Value) -> Vec<String> {
    certificate["results"]
        .as_array()
        .into_iter()
        .flatten()
        .flat_map(|table| table["rows"].as_array().into_iter().flatten())
        .flat_map(|row| [&row["value"], &row["expanded_u"]])
        .filter_map(|v| v.as_str().map(str::to_owned))
        .collect()
}
