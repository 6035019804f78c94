//! The operator panel in a real browser: headless Chromium over WebDriver (Debian's
//! `chromium` and `chromium-driver`), driven by fantoccini, against the real `strapcal serve`
//! binary on loopback with a real SQLite file.
//!
//! One walk through the station as its users have it: an anonymous visitor and a viewer
//! cannot start a run; an operator logs in, starts a `full` calibration of the simulated
//! block with operator prompts, answers every prompt on the page (one Repeat), watches it
//! pass live; the serial is searched, the device page and the run page open, the
//! certificate's PDF is downloaded and checked (pdftoppm renders it, pdftotext finds the
//! serial and every coefficient); a second run is aborted from the page and shows
//! `aborted`. Screenshots of every page go to `target/screenshots/`; the latency from a
//! sample reaching the station to its figures on the page is written to
//! `target/screenshots/latency.json` and printed.
//!
//! Chromium missing: the test installs it with apt-get when it runs as root, else fails
//! saying how to install it. It never passes by skipping.

mod support;

use std::time::{Duration, Instant};

use fantoccini::{Client, Locator};
use serde_json::Value;

use support::{Browser, Station, screenshot, wait_until};

/// How long a whole prompted `full` calibration may take in the browser.
const RUN_TIMEOUT: Duration = Duration::from_secs(240);

/// The text of the element `css` selects.
///
/// A page that navigates between the find and the read leaves the element
/// stale, and a find while the next page is still loading finds nothing yet;
/// both are tried again (for up to about 5 s) on the new page.
async fn text(client: &Client, css: &str) -> String {
    let mut tries = 0;
    loop {
        let error = match client.find(Locator::Css(css)).await {
            Ok(element) => match element.text().await {
                Ok(text) => return text,
                Err(e) if e.is_stale_element_reference() => e,
                Err(e) => panic!("{css}: {e}"),
            },
            Err(e) if e.is_no_such_element() => e,
            Err(e) => panic!("{css}: {e}"),
        };
        if tries == 100 {
            let url = client.current_url().await.map(|u| u.to_string());
            let page = match client.source().await {
                Ok(source) => source.chars().take(2000).collect::<String>(),
                Err(e) => format!("(no page source: {e})"),
            };
            panic!("{css}: {error}\nat {url:?}, the page reads:\n{page}");
        }
        tries += 1;
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// Clicks the element `css` selects.
async fn click(client: &Client, css: &str) {
    client
        .find(Locator::Css(css))
        .await
        .unwrap_or_else(|e| panic!("{css}: {e}"))
        .click()
        .await
        .unwrap_or_else(|e| panic!("clicking {css}: {e}"));
}

/// Types `keys` into the (emptied) field `css` selects.
async fn fill(client: &Client, css: &str, keys: &str) {
    let field = client
        .find(Locator::Css(css))
        .await
        .unwrap_or_else(|e| panic!("{css}: {e}"));
    field.clear().await.unwrap();
    field.send_keys(keys).await.unwrap();
}

/// Logs in on the login form as `name`.
async fn log_in(client: &Client, station: &Station, name: &str) {
    client.goto(&station.url("/login")).await.unwrap();
    fill(client, "input[name=name]", name).await;
    fill(client, "input[name=password]", support::PASSWORD).await;
    click(client, "form button[type=submit]").await;
    let deadline = Instant::now() + Duration::from_secs(10);
    while client
        .current_url()
        .await
        .unwrap()
        .path()
        .starts_with("/login")
    {
        if Instant::now() > deadline {
            screenshot(client, &format!("login-{name}-failed")).await;
            panic!(
                "log in as {name}: still on the login page: {}",
                text(client, "main").await
            );
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// Fills and submits the start form; the new card's live id.
async fn start_run(client: &Client, station: &Station, serial: &str) -> u64 {
    start(client, station, serial, "full", "prompt").await
}

/// Starts `procedure` on the simulated block `serial`, moved by `rig`: the live id.
async fn start(
    client: &Client,
    station: &Station,
    serial: &str,
    procedure: &str,
    rig: &str,
) -> u64 {
    client.goto(&station.url("/panel")).await.unwrap();
    fill(client, "#serial", serial).await;
    click(client, &format!("#procedure option[value={procedure}]")).await;
    click(client, &format!("#rig option[value={rig}]")).await;
    click(client, "#start-button").await;
    wait_until("the start answer", Duration::from_secs(10), || async {
        text(client, "#start-result").await.starts_with("Started")
    })
    .await;
    let result = text(client, "#start-result").await;
    result
        .trim_start_matches("Started (live run ")
        .trim_end_matches(").")
        .parse()
        .unwrap_or_else(|_| panic!("start result {result:?}"))
}

/// The card's state (`data-state`: the badge's text is shown upper case).
async fn state(client: &Client, id: u64) -> String {
    client
        .find(Locator::Css(&format!("#run-{id}")))
        .await
        .unwrap()
        .attr("data-state")
        .await
        .unwrap()
        .unwrap_or_default()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_operator_calibrates_a_block_from_the_browser() {
    let station = Station::start().await;
    let browser = Browser::start().await;
    let client = browser.client.clone();

    // Anonymous: the panel shows the runs but no start form.
    client.goto(&station.url("/panel")).await.unwrap();
    let refused = text(&client, "#start-refused").await;
    assert!(refused.contains("needs the role operator"), "{refused}");
    assert!(client.find(Locator::Css("#start")).await.is_err());
    screenshot(&client, "panel-anonymous").await;

    // A viewer: signed in, still no start form; the API refuses a start with the session.
    log_in(&client, &station, "vera").await;
    client.goto(&station.url("/panel")).await.unwrap();
    let refused = text(&client, "#start-refused").await;
    assert!(refused.contains("user:vera (viewer)"), "{refused}");
    let status = station
        .post_with_cookies(
            &client,
            "/api/panel/runs",
            r#"{"board":"sim","procedure":"full","serial":"BR-0001"}"#,
        )
        .await;
    assert_eq!(status, 403, "a viewer's start is refused");
    client.delete_all_cookies().await.unwrap();

    // The operator starts a prompted full calibration of the simulated block.
    log_in(&client, &station, "otto").await;
    client.goto(&station.url("/panel")).await.unwrap();
    screenshot(&client, "panel-operator").await;
    let id = start_run(&client, &station, "BR-0001").await;
    let deadline = Instant::now() + RUN_TIMEOUT;
    let mut answered = 0;
    let mut repeated = false;
    let mut last_instruction = String::new();
    loop {
        if Instant::now() > deadline {
            screenshot(&client, "panel-timeout").await;
            let (_, _, panel) = station.get_with_cookies(&client, "/api/panel").await;
            panic!(
                "the run did not end in {RUN_TIMEOUT:?}: {} / {} / {}",
                String::from_utf8_lossy(&panel),
                text(&client, "#stream-state").await,
                text(&client, &format!("#run-{id}")).await
            );
        }
        let now = state(&client, id).await;
        if now != "running" && now != "starting" {
            break;
        }
        let button = client
            .find(Locator::Css(&format!("#run-{id} [data-answer=continue]")))
            .await;
        let Ok(button) = button else {
            tokio::time::sleep(Duration::from_millis(50)).await;
            continue;
        };
        let instruction = text(&client, &format!("#run-{id} [data-field=instruction]")).await;
        if answered == 0 && !repeated {
            // The first prompt: its drawing is on the page; Repeat asks it again.
            let img = client
                .find(Locator::Css(&format!("#run-{id} .prompt img")))
                .await
                .expect("a position prompt has its drawing");
            let alt = img.attr("alt").await.unwrap().unwrap_or_default();
            assert!(alt.contains("body axes"), "{alt}");
            screenshot(&client, "panel-prompt").await;
            click(&client, &format!("#run-{id} [data-answer=repeat]")).await;
            repeated = true;
            last_instruction = instruction;
            tokio::time::sleep(Duration::from_millis(300)).await;
            continue;
        }
        if answered == 0 {
            assert_eq!(instruction, last_instruction, "Repeat asks the same again");
            // A reload shows the same state: the same question, still open.
            client.refresh().await.unwrap();
            client
                .wait()
                .for_element(Locator::Css(&format!("#run-{id} [data-answer=continue]")))
                .await
                .expect("the open question survives a reload");
            let again = text(&client, &format!("#run-{id} [data-field=instruction]")).await;
            assert_eq!(again, instruction, "after a reload");
            // The keyboard alone: Continue has the focus, Enter answers.
            let focused = client
                .execute(
                    "return document.activeElement.dataset.answer || '';",
                    vec![],
                )
                .await
                .unwrap();
            assert_eq!(
                focused, "continue",
                "the new question's Continue has the focus"
            );
            client
                .active_element()
                .await
                .unwrap()
                .send_keys("\u{E007}")
                .await
                .unwrap();
            answered += 1;
            tokio::time::sleep(Duration::from_millis(100)).await;
            continue;
        }
        if button.click().await.is_ok() {
            answered += 1;
            // The answered prompt leaves before the next one comes.
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    }
    assert_eq!(
        state(&client, id).await,
        "passed",
        "{}",
        text(&client, &format!("#run-{id}")).await
    );
    assert!(answered >= 6, "answered {answered} prompts");
    screenshot(&client, "panel-passed").await;
    let latency: Vec<f64> = client
        .execute("return window.strapcalLatencyMs;", vec![])
        .await
        .unwrap()
        .as_array()
        .unwrap()
        .iter()
        .filter_map(Value::as_f64)
        .collect();
    support::report_latency(&latency);
    let run_link = client
        .find(Locator::Css(&format!("#run-{id} [data-field=run] a")))
        .await
        .unwrap();
    let run_path = run_link.attr("href").await.unwrap().unwrap();
    let run_id: i64 = run_path.trim_start_matches("/runs/").parse().unwrap();

    // Search the serial from the overview, open the device page.
    client.goto(&station.url("/")).await.unwrap();
    fill(&client, "#q", "br-00").await;
    click(&client, "form.search button").await;
    // The overview may list BR-0001 itself: wait for the search page, so
    // the link clicked is not one on the page being left.
    wait_until("the search page", Duration::from_secs(10), || async {
        client.current_url().await.unwrap().path() == "/devices"
    })
    .await;
    client
        .wait()
        .for_element(Locator::LinkText("BR-0001"))
        .await
        .expect("the search finds the serial, ignoring case")
        .click()
        .await
        .unwrap();
    wait_until("the device page", Duration::from_secs(10), || async {
        client.current_url().await.unwrap().path() == "/devices/BR-0001"
    })
    .await;
    screenshot(&client, "device").await;
    let drift = client
        .find_all(Locator::Css("section.drift img"))
        .await
        .unwrap();
    assert!(
        !drift.is_empty(),
        "the device page plots the coefficients' drift"
    );

    // The run page, and the certificate's PDF.
    client.goto(&station.url(&run_path)).await.unwrap();
    let body = text(&client, "main").await;
    assert!(body.contains("BR-0001"), "the run page names the serial");
    screenshot(&client, "run").await;
    client
        .find(Locator::LinkText("Calibration certificate"))
        .await
        .expect("a passed run links its certificate")
        .click()
        .await
        .unwrap();
    wait_until("the certificate page", Duration::from_secs(10), || async {
        client
            .current_url()
            .await
            .unwrap()
            .path()
            .ends_with("/certificate")
    })
    .await;
    screenshot(&client, "certificate-page").await;
    support::check_certificate(&client, &station, run_id, "BR-0001").await;

    // A second run, aborted from the page.
    let second = start_run(&client, &station, "BR-0002").await;
    client
        .wait()
        .at_most(Duration::from_secs(60))
        .for_element(Locator::Css(&format!(
            "#run-{second} [data-answer=continue]"
        )))
        .await
        .expect("the second run prompts");
    click(&client, &format!("#run-{second} [data-action=abort]")).await;
    client
        .accept_alert()
        .await
        .expect("the abort asks to confirm");
    wait_until("the aborted state", Duration::from_secs(30), || async {
        state(&client, second).await == "aborted"
    })
    .await;
    screenshot(&client, "panel-aborted").await;

    // An engineer authorizes the certificate from its page.
    client.delete_all_cookies().await.unwrap();
    log_in(&client, &station, "erin").await;
    client
        .goto(&station.url(&format!("/runs/{run_id}/certificate")))
        .await
        .unwrap();
    click(&client, "section.signoff button").await;
    wait_until("the sign-off", Duration::from_secs(10), || async {
        text(&client, "section.signoff")
            .await
            .contains("Authorized by erin")
    })
    .await;
    screenshot(&client, "certificate-signed").await;

    // A new channel calibration leaves the sensor sets stale; the two runs compared.
    let channels = start(&client, &station, "BR-0001", "channels", "auto").await;
    wait_until(
        "the channel run passing",
        Duration::from_secs(60),
        || async { state(&client, channels).await == "passed" },
    )
    .await;
    let link = client
        .find(Locator::Css(&format!("#run-{channels} [data-field=run] a")))
        .await
        .unwrap();
    let channel_run = link.attr("href").await.unwrap().unwrap();
    let channel_run = channel_run.trim_start_matches("/runs/");
    client.goto(&station.url("/devices/BR-0001")).await.unwrap();
    client
        .find(Locator::Css(".stale-badge"))
        .await
        .expect("the sensor sets are marked stale");
    client
        .goto(&station.url(&format!(
            "/devices/BR-0001/compare?a={run_id}&b={channel_run}"
        )))
        .await
        .unwrap();
    let compared = text(&client, "main").await;
    assert!(
        compared.contains("B − A") && compared.contains("z"),
        "{compared}"
    );
    screenshot(&client, "compare").await;
    station.check_stored(run_id, "BR-0002").await;
    browser.close().await;
}
