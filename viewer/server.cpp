#include "viewer/server.h"

#include <atomic>
#include <chrono>
#include <exception>
#include <thread>

#include <sys/socket.h>

#include <httplib.h>
#include <nlohmann/json.hpp>

#include "datasets/error.h"

namespace vplane::viewer {

extern const char page_html[];  // viewer/page.html, embedded at build time

namespace {

using nlohmann::json;

void send_json(httplib::Response& res, const json& j, int status = 200) {
  res.status = status;
  res.set_header("Cache-Control", "no-store");
  res.set_content(j.dump(), "application/json");
}

void send_error(httplib::Response& res, int status, const std::string& message) {
  send_json(res, {{"error", message}}, status);
}

void send_png(httplib::Response& res, const Picture& p, const char* download_name) {
  if (p.png.empty()) return send_error(res, 404, "request: no such image yet");
  res.set_header("Cache-Control", "no-store");
  res.set_header("X-Image-Version", std::to_string(p.version));
  if (download_name) res.set_header("Content-Disposition", std::string("attachment; filename=\"") + download_name + "\"");
  res.set_content(p.png, "image/png");
}

// A request handler that answers bad input with 400 and one line, and an
// unexpected failure with 500: the server never goes down with a request.
template <class F>
httplib::Server::Handler guarded(F f) {
  return [f](const httplib::Request& req, httplib::Response& res) {
    try {
      f(req, res);
    } catch (const datasets::InputError& e) {
      send_error(res, 400, e.what());
    } catch (const std::exception& e) {
      send_error(res, 500, std::string("server: ") + e.what());
    }
  };
}

}  // namespace

int serve(const std::function<Session&()>& make, const ServeOptions& options) {
  httplib::Server svr;
  // SO_REUSEADDR only: httplib's default also sets SO_REUSEPORT, with which
  // a second server binds a port that one already listens on, and the two
  // take each other's requests.
  svr.set_socket_options([](int sock) {
    int yes = 1;
    ::setsockopt(sock, SOL_SOCKET, SO_REUSEADDR, &yes, sizeof(yes));
  });
  int port = options.port;
  if (port == 0) {
    port = svr.bind_to_any_port(options.host);
    if (port < 0) throw datasets::InputError("serve", "cannot listen on " + options.host);
  } else if (!svr.bind_to_port(options.host, port)) {
    throw datasets::InputError("serve", "cannot listen on " + options.host + ":" + std::to_string(port) +
                                            " (in use, or not an address of this machine)");
  }
  // Who may ask: the Host must be this server's address (a page on another
  // site that renamed itself to 127.0.0.1 by DNS gets no answer), a POST
  // must come from this page (Origin, when the browser sends one) with a
  // JSON body (which a cross-site form cannot send without asking first),
  // and a body must say its length (a chunked one would not be bounded).
  const auto loopback = [](const std::string& h) { return h == "127.0.0.1" || h == "localhost" || h == "::1"; };
  const std::string port_text = std::to_string(port);
  const bool local_only = loopback(options.host);
  auto host_ok = [&](const std::string& h) {
    const auto colon = h.rfind(':');
    if (colon == std::string::npos || h.substr(colon + 1) != port_text) return false;
    std::string name = h.substr(0, colon);
    if (name.size() > 1 && name.front() == '[' && name.back() == ']') name = name.substr(1, name.size() - 2);
    return !local_only || loopback(name);
  };
  svr.set_pre_routing_handler([&](const httplib::Request& req, httplib::Response& res) {
    if (req.has_header("Transfer-Encoding")) {
      send_error(res, 411, "request: a body must come with its Content-Length (no chunked transfer)");
      return httplib::Server::HandlerResponse::Handled;
    }
    const std::string host = req.get_header_value("Host");
    if (!host_ok(host)) {
      send_error(res, 403, "request: refused: Host '" + host.substr(0, 100) + "' is not this server's address");
      return httplib::Server::HandlerResponse::Handled;
    }
    if (req.method == "POST") {
      const std::string origin = req.get_header_value("Origin");
      if (!origin.empty() && origin != "http://" + host) {
        send_error(res, 403, "request: refused: a request from another site (" + origin.substr(0, 100) + ")");
        return httplib::Server::HandlerResponse::Handled;
      }
      const std::string type = req.get_header_value("Content-Type");
      if (type.rfind("application/json", 0) != 0) {
        send_error(res, 415, "request: the body must be application/json");
        return httplib::Server::HandlerResponse::Handled;
      }
    }
    return httplib::Server::HandlerResponse::Unhandled;
  });
  Session& session = make();
  svr.set_payload_max_length(options.max_body);
  svr.set_read_timeout(10, 0);
  svr.set_write_timeout(10, 0);
  svr.set_keep_alive_max_count(100);

  svr.Get("/", [](const httplib::Request&, httplib::Response& res) {
    res.set_header("Cache-Control", "no-store");
    res.set_header("Content-Security-Policy", "default-src 'self'; style-src 'unsafe-inline'; script-src 'unsafe-inline'; img-src 'self' blob:");
    res.set_content(page_html, "text/html; charset=utf-8");
  });
  svr.Get("/api/state", guarded([&](const httplib::Request&, httplib::Response& res) { send_json(res, session.state()); }));
  svr.Get("/api/image.png", guarded([&](const httplib::Request& req, httplib::Response& res) {
            send_png(res, session.image(), req.has_param("download") ? "vplane.png" : nullptr);
          }));
  svr.Get("/api/diff.png", guarded([&](const httplib::Request&, httplib::Response& res) {
            send_png(res, session.diff(), nullptr);
          }));
  svr.Get("/api/protocol.json", guarded([&](const httplib::Request& req, httplib::Response& res) {
            res.set_header("Cache-Control", "no-store");
            if (req.has_param("download"))
              res.set_header("Content-Disposition", "attachment; filename=\"vplane-session.json\"");
            res.set_content(session.protocol_json(), "application/json");
          }));
  svr.Post("/api/edit", guarded([&](const httplib::Request& req, httplib::Response& res) {
             send_json(res, session.edit(req.body));
           }));
  svr.Post("/api/undo", guarded([&](const httplib::Request&, httplib::Response& res) { send_json(res, session.undo()); }));
  svr.Post("/api/reset", guarded([&](const httplib::Request&, httplib::Response& res) { send_json(res, session.reset()); }));
  svr.Post("/api/compare", guarded([&](const httplib::Request&, httplib::Response& res) { send_json(res, session.compare()); }));
  svr.Post("/api/config", guarded([&](const httplib::Request& req, httplib::Response& res) {
             send_json(res, session.configure(req.body));
           }));
  // Whatever else went wrong (no route, a body too large) also gets one line.
  svr.set_error_handler([&](const httplib::Request& req, httplib::Response& res) {
    if (!res.body.empty()) return;
    if (res.status == 413)
      send_error(res, 413, "request: the body is over " + std::to_string(options.max_body) + " bytes");
    else if (res.status == 404)
      send_error(res, 404, "request: no such resource: " + req.method + " " + req.path);
    else
      send_error(res, res.status, "request: refused (HTTP " + std::to_string(res.status) + ")");
  });

  std::atomic<bool> done{false};
  std::thread watch([&] {
    while (!done) {
      if (options.stop && options.stop()) {
        svr.stop();
        break;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
  });
  const std::string host = options.host.find(':') != std::string::npos ? "[" + options.host + "]" : options.host;
  if (options.on_listen) options.on_listen("http://" + host + ":" + std::to_string(port) + "/");
  svr.listen_after_bind();
  done = true;
  watch.join();
  return 0;
}

}  // namespace vplane::viewer
