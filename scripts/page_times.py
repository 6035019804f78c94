#!/usr/bin/env python3
"""Sizes and server times of the station's pages (issue 12's closing figures).

Usage: page_times.py BASE_URL SERIAL [N]   e.g. page_times.py http://127.0.0.1:18080 SIM-0000050

Sequential requests over one keep-alive connection (concurrency 1), N per page (default
200), after 10 warm-up requests; prints bytes, p50 and p99 in ms. Finds the device's runs
through the API, so any populated database works.
"""
import http.client
import json
import statistics
import sys
import time
from urllib.parse import urlparse


def main():
    base, serial = sys.argv[1], sys.argv[2]
    n = int(sys.argv[3]) if len(sys.argv) > 3 else 200
    url = urlparse(base)
    conn = http.client.HTTPConnection(url.hostname, url.port)

    def get(path):
        conn.request("GET", path, headers={"Host": "127.0.0.1"})
        response = conn.getresponse()
        body = response.read()
        return response.status, body

    status, body = get(f"/api/devices/{serial}/runs")
    runs = json.loads(body)
    assert status == 200, body
    passed = [r["id"] for r in runs if r["status"] == "passed"]
    newest = passed[0]
    pages = [
        "/panel",
        "/static/panel.js",
        f"/devices/{serial}",
        f"/runs/{newest}",
        f"/devices/{serial}/drift/offset.ax.svg",
        f"/runs/{newest}/certificate",
        f"/runs/{newest}/certificate.pdf",
    ]
    if len(passed) > 1:
        pages.append(f"/devices/{serial}/compare?a={passed[1]}&b={passed[0]}")
    print(f"{'page':58} {'status':>6} {'bytes':>8} {'p50 ms':>8} {'p99 ms':>8}")
    for page in pages:
        for _ in range(10):
            get(page)
        times = []
        for _ in range(n):
            start = time.perf_counter()
            status, body = get(page)
            times.append((time.perf_counter() - start) * 1000)
        times.sort()
        p99 = times[min(len(times) - 1, round(0.99 * (len(times) - 1)))]
        print(f"{page:58} {status:>6} {len(body):>8} {statistics.median(times):>8.2f} {p99:>8.2f}")


if __name__ == "__main__":
    main()
