// locus-monitor: a read-only DDS participant (role `monitor`) that serves a live web page of
// every run on its domain (docs/MONITOR.md).
//   locus-monitor --domain D [--run NAME] [--security DIR] [--profile P --discovery-server IP:PORT
//                 --tcp-peer IP:PORT] [--run-dir DIR]... [--http ADDR:PORT]
// --http defaults to 127.0.0.1:8080 (port 0: any free port, printed); any other address than the
// loopback serves the page to the network, which the user chooses explicitly.
#include <arpa/inet.h>
#include <httplib.h>

#include <atomic>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include <CLI/CLI.hpp>
#include <fmt/format.h>

#include "common/status.h"
#include "common/stop_signal.h"
#include "idl/dds.h"
#include "learner/monitor/monitor_transport.h"
#include "learner/monitor/page.h"
#include "learner/monitor/run_book.h"

namespace {

using locus::monitor::Clock;

int Fail(const std::string& message) {
  std::fprintf(stderr, "locus-monitor: error: %s\n", message.c_str());
  return 2;
}

struct HttpAddress {
  std::string host;
  int port = 0;
};

// "ADDR:PORT" with ADDR an IPv4 address (or "localhost") and PORT 0..65535.
locus::StatusOr<HttpAddress> ParseHttp(const std::string& text) {
  const size_t colon = text.rfind(':');
  const auto bad = [&](const std::string& why) {
    return locus::InvalidArgument(fmt::format("--http '{}': {}", text, why));
  };
  if (colon == std::string::npos) return bad("expected ADDR:PORT, e.g. 127.0.0.1:8080");
  HttpAddress a;
  a.host = text.substr(0, colon);
  if (a.host == "localhost") a.host = "127.0.0.1";
  in_addr addr{};
  if (inet_pton(AF_INET, a.host.c_str(), &addr) != 1)
    return bad("'" + a.host + "' is not an IPv4 address");
  const std::string port = text.substr(colon + 1);
  if (port.empty() || port.size() > 5 ||
      port.find_first_not_of("0123456789") != std::string::npos || std::stoi(port) > 65535)
    return bad("the port '" + port + "' is not a number in 0..65535");
  a.port = std::stoi(port);
  return a;
}

bool Loopback(const std::string& host) { return host.rfind("127.", 0) == 0; }

void Send(httplib::Response& res, const std::string& body, const char* type) {
  res.set_header("Cache-Control", "no-store");
  res.set_header("X-Content-Type-Options", "nosniff");
  res.set_header("Content-Security-Policy",
                 "default-src 'self'; style-src 'self' 'unsafe-inline'; object-src 'none'");
  res.set_content(body, type);
}

// The routes: GET only (HEAD is GET without the body); every other method is refused.
void Route(httplib::Server& server, locus::monitor::RunBook& book, std::mutex& mu,
           const locus::monitor::PageContext& context) {
  namespace m = locus::monitor;
  const std::string name = "([A-Za-z0-9._-]{1,64})";
  server.Get("/", [&](const httplib::Request&, httplib::Response& res) {
    std::lock_guard lock(mu);
    Send(res, m::IndexPage(book, context, Clock::now()), "text/html; charset=utf-8");
  });
  server.Get("/run/" + name, [&](const httplib::Request& req, httplib::Response& res) {
    std::lock_guard lock(mu);
    auto page = m::RunPage(book, req.matches[1], context, Clock::now());
    if (!page) {
      res.status = 404;
      return Send(res, "no such run\n", "text/plain; charset=utf-8");
    }
    Send(res, *page, "text/html; charset=utf-8");
  });
  server.Get("/api/runs", [&](const httplib::Request&, httplib::Response& res) {
    std::lock_guard lock(mu);
    Send(res, m::Dump(m::RunsApi(book, Clock::now())), "application/json");
  });
  const auto api = [&](bool curve) {
    return [&, curve](const httplib::Request& req, httplib::Response& res) {
      std::lock_guard lock(mu);
      auto out =
          curve ? m::CurveApi(book, req.matches[1]) : m::RunApi(book, req.matches[1], Clock::now());
      if (!out) {
        res.status = 404;
        return Send(res, R"({"error":"no such run"})", "application/json");
      }
      Send(res, m::Dump(*out), "application/json");
    };
  };
  server.Get("/api/run/" + name, api(false));
  server.Get("/api/run/" + name + "/curve", api(true));
  server.Get("/static/monitor.js", [](const httplib::Request&, httplib::Response& res) {
    Send(res, std::string(m::MonitorScript()), "text/javascript");
  });
  server.Get("/static/chart.min.js", [](const httplib::Request&, httplib::Response& res) {
    Send(res, std::string(m::ChartJs()), "text/javascript");
  });
  const auto refuse = [](const httplib::Request&, httplib::Response& res) {
    res.status = 405;
    res.set_header("Allow", "GET, HEAD");
    res.set_content("locus-monitor serves GET only\n", "text/plain");
  };
  server.Post(".*", refuse);
  server.Put(".*", refuse);
  server.Patch(".*", refuse);
  server.Delete(".*", refuse);
  server.Options(".*", refuse);
  server.set_payload_max_length(4096);
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"locus-monitor: a live web page of every run on a DDS domain (read-only)"};
  locus::dds::TransportOptions transport;
  std::string http = "127.0.0.1:8080";
  std::vector<std::string> run_dirs;
  locus::monitor::RunBook::Options book_options;
  app.add_option("--domain", transport.domain, "DDS domain id")->check(CLI::Range(0, 232));
  app.add_option("--run", transport.run, "Watch this run only (default: every run on the domain)");
  app.add_option("--security", transport.security_dir,
                 "DDS Security directory (deploy/security/make-certs.sh); role monitor")
      ->check(CLI::ExistingDirectory);
  app.add_option("--profile", transport.participant_profile,
                 "DDS participant profile (locus_shm, locus_udp, locus_tcp)");
  app.add_option("--discovery-server", transport.discovery_server,
                 "IP:PORT of a Fast DDS discovery server");
  app.add_option("--tcp-peer", transport.tcp_peers,
                 "With --profile locus_tcp: IP:PORT of the learner's TCP listener (repeatable)");
  app.add_option("--dds-profiles", transport.profiles_file, "Fast DDS XML profiles")
      ->check(CLI::ExistingFile);
  app.add_option("--run-dir", run_dirs,
                 "Also read a run directory's eval.csv and train.csv (the run of its name; "
                 "repeatable): a finished run's page shows its whole history")
      ->check(CLI::ExistingDirectory);
  app.add_option("--http", http, "ADDR:PORT to serve on (port 0: any free one)");
  app.add_option("--max-points", book_options.max_points, "Curve points kept per run")
      ->check(CLI::Range(16, 1 << 20));
  CLI11_PARSE(app, argc, argv);

  auto address = ParseHttp(http);
  if (!address.ok()) return Fail(address.status().message());
  if (!transport.run.empty())
    if (auto ok = locus::dds::CheckRunName(transport.run, "--run"); !ok.ok())
      return Fail(ok.message());
  locus::monitor::RunBook book(book_options);
  for (const std::string& dir : run_dirs) {
    const std::string name =
        locus::dds::RunNameFrom(std::filesystem::path(dir).lexically_normal().filename().string());
    if (auto loaded = book.LoadRunDir(dir, name); !loaded.ok()) return Fail(loaded.message());
  }
  auto monitor = locus::monitor::MonitorTransport::Create(transport);
  if (!monitor.ok()) return Fail(monitor.status().message());

  std::mutex mu;
  locus::monitor::PageContext context;
  context.domain = transport.domain;
  context.secured = !transport.security_dir.empty();
  httplib::Server server;
  Route(server, book, mu, context);
  int port = address->port;
  if (port == 0) {
    port = server.bind_to_any_port(address->host);
    if (port < 0) return Fail(fmt::format("--http {}: cannot bind a port", http));
  } else if (!server.bind_to_port(address->host, port)) {
    return Fail(
        fmt::format("--http {}: cannot listen there (is the port in use, or the address "
                    "not this machine's?)",
                    http));
  }
  if (!Loopback(address->host))
    std::fprintf(stderr,
                 "locus-monitor: warning: serving on %s, not the loopback: anyone who reaches "
                 "this address sees the runs\n",
                 address->host.c_str());
  std::printf("locus-monitor: serving http://%s:%d/ for DDS domain %d (%s)\n",
              address->host.c_str(), port, transport.domain,
              transport.run.empty() ? "every run" : ("run " + transport.run).c_str());
  std::fflush(stdout);
  std::thread serving([&] { server.listen_after_bind(); });
  const std::atomic<bool>& stop = locus::InstallStopSignals();
  while (!stop.load()) {
    {
      std::lock_guard lock(mu);
      (*monitor)->Poll(book, Clock::now());
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(100));  // the poll period
  }
  server.stop();
  serving.join();
  return 0;
}
