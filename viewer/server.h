// The viewer's HTTP server (cpp-httplib): one page and a small JSON API over
// a Session (viewer/session.h).
//
//   GET  /                    the page (viewer/page.html, built in)
//   GET  /api/state           settings, classes, progress, edits (JSON)
//   GET  /api/image.png       the current image (?download=1: as a file)
//   GET  /api/diff.png        |shown - exact| x 16 after /api/compare
//   GET  /api/protocol.json   the session as a protocol (`vplane protocol`)
//   POST /api/edit            {"op", "classes", "region", "depth", "factor"}
//   POST /api/undo, /api/reset, /api/compare
//   POST /api/config          {"method", "rate", "camera"}
//
// A bad request gets status 400 (413 for a body over max_body) and
// {"error": "one line"}, and changes nothing. It binds 127.0.0.1 unless told
// otherwise; no request names a file.
#pragma once

#include <functional>
#include <string>

#include "harness/args.h"
#include "viewer/session.h"

namespace vplane::viewer {

struct ServeOptions {
  std::string host = "127.0.0.1";
  int port = 8080;  // 0: any free port
  std::size_t max_body = 16 * 1024;
  // Called once the socket listens, with the address ("http://host:port/").
  std::function<void(const std::string&)> on_listen;
  // Polled a few times a second: true stops the server.
  std::function<bool()> stop;
};

// Binds the address (datasets::InputError when it cannot), then makes the
// session with `make` (so that a taken port is refused before the scene
// is built), then serves it until options.stop says so; returns 0.
int serve(const std::function<Session&()>& make, const ServeOptions& options);
inline int serve(Session& session, const ServeOptions& options) {
  return serve([&]() -> Session& { return session; }, options);
}

// `vplane serve` (viewer/cmd_serve.cpp).
int cmd_serve(harness::Args& args);

}  // namespace vplane::viewer
