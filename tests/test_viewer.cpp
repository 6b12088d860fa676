// The viewer's server (viewer/server.h) over HTTP on a loopback port: bad
// requests get one clear error and change nothing; an edit changes the
// image inside its region only and reports its counters; undo restores the
// image bit for bit; the session's protocol is a valid protocol; requests
// that arrive together are serialised; a request stops a running preview.
#include <gtest/gtest.h>

#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <sys/time.h>
#include <unistd.h>

#include <atomic>
#include <future>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include <httplib.h>
#include <nlohmann/json.hpp>
#include <OpenImageIO/filesystem.h>
#include <OpenImageIO/imageio.h>

#include "datasets/phantom.h"
#include "harness/protocol.h"
#include "viewer/server.h"

using namespace vplane;
using nlohmann::json;

namespace {

struct Rgb {
  int width = 0, height = 0;
  std::vector<unsigned char> px;  // RGB, row 0 at the top
};

Rgb decode(const std::string& png) {
  std::vector<unsigned char> bytes(png.begin(), png.end());
  OIIO::Filesystem::IOMemReader mem(bytes.data(), bytes.size());
  auto in = OIIO::ImageInput::open("image.png", nullptr, &mem);
  EXPECT_TRUE(in) << OIIO::geterror();
  Rgb r;
  if (!in) return r;
  const OIIO::ImageSpec& s = in->spec();
  r.width = s.width;
  r.height = s.height;
  EXPECT_EQ(s.nchannels, 3);
  r.px.resize(static_cast<std::size_t>(s.width) * s.height * 3);
  EXPECT_TRUE(in->read_image(0, 0, 0, 3, OIIO::TypeDesc::UINT8, r.px.data()));
  return r;
}

// One server for the suite: the sloth phantom at scale 1, levels 0..2.
class Viewer : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    viewer::Source src;
    datasets::PhantomOptions po;
    po.labels = false;
    src.volume = std::make_shared<const datasets::Volume>(datasets::make_phantom(po).volume);
    src.tf = datasets::TransferFunction::sloth_default();
    src.name = "sloth";
    src.volume_json = {{"phantom", "sloth"}, {"scale", 1}, {"seed", 1}};
    src.levels = 2;
    session_ = new viewer::Session(std::move(src));
    std::promise<std::string> url;
    auto got = url.get_future();
    server_ = new std::thread([&url] {
      viewer::ServeOptions o;
      o.port = 0;
      o.on_listen = [&url](const std::string& u) { url.set_value(u); };
      o.stop = [] { return stop_.load(); };
      viewer::serve(*session_, o);
    });
    const std::string u = got.get();  // "http://127.0.0.1:PORT/"
    port_ = std::stoi(u.substr(u.rfind(':') + 1));
    session_->wait_idle();
  }
  static void TearDownTestSuite() {
    stop_ = true;
    server_->join();
    delete server_;
    delete session_;
  }

  httplib::Client client() const { return httplib::Client("127.0.0.1", port_); }
  json state() {
    auto r = client().Get("/api/state");
    EXPECT_TRUE(r);
    return r ? json::parse(r->body) : json();
  }
  std::string image() {
    auto r = client().Get("/api/image.png");
    EXPECT_TRUE(r);
    EXPECT_EQ(r->status, 200);
    EXPECT_EQ(r->get_header_value("Content-Type"), "image/png");
    return r ? r->body : std::string();
  }
  // A POST that must fail: status, one line naming the problem, nothing changed.
  void refused(const std::string& path, const std::string& body, int status, const std::string& words) {
    SCOPED_TRACE(path + " " + body.substr(0, 80));
    const std::string before = image();
    const json s0 = state();
    auto r = client().Post(path.c_str(), body, "application/json");
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, status);
    const json j = json::parse(r->body);
    ASSERT_TRUE(j.contains("error"));
    const std::string e = j["error"].get<std::string>();
    EXPECT_EQ(e.find('\n'), std::string::npos) << e;
    EXPECT_EQ(e.rfind("request: ", 0), 0u) << e;
    EXPECT_NE(e.find(words), std::string::npos) << e;
    EXPECT_EQ(image(), before);
    const json s1 = state();
    EXPECT_EQ(s1["edits"], s0["edits"]);
    EXPECT_EQ(s1["version"], s0["version"]);
    EXPECT_EQ(s1["method"], s0["method"]);
    EXPECT_EQ(s1["rate"], s0["rate"]);
    EXPECT_EQ(s1["camera"], s0["camera"]);
    EXPECT_EQ(s1["progress"]["stopped_by"], s0["progress"]["stopped_by"]);
  }
  // The same for a request built by hand: headers as given.
  void refused_raw(const httplib::Headers& headers, const std::string& body, const char* type, int status,
                   const std::string& words) {
    const std::string before = image();
    httplib::Client cl("127.0.0.1", port_);
    auto r = cl.Post("/api/edit", headers, body, type);
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, status);
    EXPECT_NE(json::parse(r->body)["error"].get<std::string>().find(words), std::string::npos) << r->body;
    EXPECT_EQ(image(), before);
    EXPECT_EQ(state()["edits"].size(), 0u);
  }

  static inline viewer::Session* session_ = nullptr;
  static inline std::thread* server_ = nullptr;
  static inline std::atomic<bool> stop_{false};
  static inline int port_ = 0;
};

TEST_F(Viewer, ServesThePageStateAndImage) {
  auto page = client().Get("/");
  ASSERT_TRUE(page);
  EXPECT_EQ(page->status, 200);
  EXPECT_NE(page->body.find("<title>vplane viewer</title>"), std::string::npos);
  // Nothing is fetched from elsewhere.
  EXPECT_EQ(page->body.find("http://"), std::string::npos);
  EXPECT_EQ(page->body.find("https://"), std::string::npos);
  const json s = state();
  EXPECT_EQ(s["width"], 128);
  EXPECT_EQ(s["height"], 197);
  EXPECT_EQ(s["method"], "vp");
  EXPECT_EQ(s["classes"].size(), 6u);
  EXPECT_EQ(s["progress"]["running"], false);
  EXPECT_EQ(s["progress"]["stopped_by"], "level 0");
  const Rgb img = decode(image());
  EXPECT_EQ(img.width, 128);
  EXPECT_EQ(img.height, 197);
}

TEST_F(Viewer, BadRequestsChangeNothing) {
  refused("/api/edit", "{\"op\": \"reduce\", ", 400, "not valid JSON");
  refused("/api/edit", "[1, 2]", 400, "must be a JSON object");
  refused("/api/edit", R"({"op": "reduce", "classes": ["tail"], "factor": 0.5})", 400, "unknown class 'tail'");
  refused("/api/edit", R"({"op": "reduce", "region": [0, 0, 129, 10], "factor": 0.5})", 400, "outside the 128x197 image");
  refused("/api/edit", R"({"op": "reduce", "region": [10, 0, 5, 10], "factor": 0.5})", 400, "x0 < x1");
  refused("/api/edit", R"({"op": "reduce", "factor": 1.5})", 400, "reduce factor must be in [0, 1]");
  refused("/api/edit", R"({"op": "intensify", "factor": "x"})", 400, "factor");
  refused("/api/edit", R"({"op": "melt", "factor": 0.5})", 400, "unknown op 'melt'");
  refused("/api/edit", R"({"op": "reduce", "factor": 0.5, "volume": "/etc/passwd"})", 400, "unknown key 'volume'");
  refused("/api/edit", R"({"op": "reduce", "factor": 0.5, "name": "x"})", 400, "name");
  refused("/api/edit", R"({"op": "reduce", "depth": [5, 2], "factor": 0.5})", 400, "depth");
  refused("/api/edit", R"({"op": 5, "factor": 0.5})", 400, "op must be a string");
  refused("/api/edit", R"({"op": "reduce", "factor": 1e400})", 400, "not valid JSON");
  refused("/api/edit", R"({"op": "reduce", "factor": 0.5, "region": [0, 0, 1e12, 5]})", 400, "region");
  refused("/api/edit", std::string(100000, ' '), 413, "over 16384 bytes");
  refused("/api/config", R"({"rate": 4294967304})", 400, "rate must be in [2, 64]");
  refused("/api/config", R"({"rate": 8.5})", 400, "rate must be an integer");
  refused("/api/config", R"({"method": "exact", "camera": {"type": "ortho", "size": [30000, 30000]}})", 400,
          "at most 4194304 pixels");
  refused("/api/config", R"({"rate": 1})", 400, "rate must be in [2, 64]");
  refused("/api/config", R"({"method": "splat-vp"})", 400, "method must be vp, sb, sb-array or exact");
  refused("/api/config", R"({"camera": {"type": "ortho", "fov": 30}})", 400, "does not apply to camera type ortho");
  refused("/api/config", R"({"volume": "x.vdb"})", 400, "unknown key 'volume'");
  refused("/api/undo", "", 400, "nothing to undo");
  // Requests a page of another site could make, and bodies without a length.
  refused_raw({{"Host", "evil.example:" + std::to_string(port_)}}, R"({"op": "reduce", "factor": 0})", "application/json", 403,
              "is not this server's address");
  refused_raw({{"Origin", "http://evil.example"}}, R"({"op": "reduce", "factor": 0})", "application/json", 403,
              "from another site");
  refused_raw({}, R"({"op": "reduce", "factor": 0})", "text/plain", 415, "must be application/json");
  {
    // A chunked body, by hand (the server answers before the body ends).
    const std::string before = image();
    const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
    ASSERT_GE(fd, 0);
    sockaddr_in addr{};
    addr.sin_family = AF_INET;
    addr.sin_port = htons(static_cast<std::uint16_t>(port_));
    addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    ASSERT_EQ(::connect(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr), 0);
    const std::string req = "POST /api/edit HTTP/1.1\r\nHost: 127.0.0.1:" + std::to_string(port_) +
                            "\r\nContent-Type: application/json\r\nTransfer-Encoding: chunked\r\n\r\n1000\r\n" +
                            std::string(4096, ' ') + "\r\n";
    ASSERT_EQ(::send(fd, req.data(), req.size(), 0), static_cast<ssize_t>(req.size()));
    // The whole reply: headers, then Content-Length bytes of body.
    timeval tv{5, 0};
    ::setsockopt(fd, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof tv);
    std::string reply;
    char buf[512];
    auto complete = [&] {
      const auto end = reply.find("\r\n\r\n"), cl = reply.find("Content-Length: ");
      return end != std::string::npos && cl != std::string::npos && cl < end &&
             reply.size() >= end + 4 + std::stoul(reply.substr(cl + 16));
    };
    for (ssize_t got; !complete() && (got = ::recv(fd, buf, sizeof buf, 0)) > 0;) reply.append(buf, static_cast<std::size_t>(got));
    ::close(fd);
    EXPECT_EQ(reply.rfind("HTTP/1.1 411", 0), 0u) << reply;
    EXPECT_NE(reply.find("no chunked transfer"), std::string::npos) << reply;
    EXPECT_EQ(image(), before);
  }
  auto r = client().Get("/api/nothing");
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 404);
  EXPECT_NE(json::parse(r->body)["error"].get<std::string>().find("no such resource"), std::string::npos);
}

TEST_F(Viewer, RegionalEditChangesTheRegionOnlyAndUndoRestoresIt) {
  const std::string before = image();
  const Rgb a = decode(before);
  auto r = client().Post("/api/edit", R"({"op": "reduce", "classes": ["skin", "fat", "soft"], "region": [20, 68, 100, 132], "factor": 0})",
                         "application/json");
  ASSERT_TRUE(r);
  ASSERT_EQ(r->status, 200) << r->body;
  const json e = json::parse(r->body);
  EXPECT_GT(e["seconds"].get<double>(), 0.0);
  EXPECT_GT(e["counters"]["pixels"].get<int>(), 0);
  EXPECT_GT(e["counters"]["cells_written"].get<int>(), 0);
  EXPECT_TRUE(e["counters"].contains("continued"));
  EXPECT_GT(e["bound"]["max"].get<double>(), 0.0);
  const Rgb b = decode(image());
  std::size_t inside = 0;
  for (int y = 0; y < a.height; ++y)
    for (int x = 0; x < a.width; ++x)
      for (int c = 0; c < 3; ++c) {
        const std::size_t i = (static_cast<std::size_t>(y) * a.width + x) * 3 + c;
        if (y >= 68 && y < 132 && x >= 20 && x < 100)
          inside += a.px[i] != b.px[i];
        else
          ASSERT_EQ(a.px[i], b.px[i]) << "outside the region at " << x << "," << y;
      }
  EXPECT_GT(inside, 1000u);
  EXPECT_EQ(state()["edits"].size(), 1u);
  // The session replays as a protocol.
  auto p = client().Get("/api/protocol.json");
  ASSERT_TRUE(p);
  const harness::Protocol proto = harness::parse_protocol(p->body, "session");
  ASSERT_EQ(proto.steps.size(), 2u);
  EXPECT_EQ(proto.steps[1].op, "reduce");
  EXPECT_EQ(proto.steps[1].classes.size(), 3u);
  // The exact re-render beside it: within the plane's bound.
  auto c = client().Post("/api/compare", "", "application/json");
  ASSERT_TRUE(c);
  ASSERT_EQ(c->status, 200) << c->body;
  const json cj = json::parse(c->body);
  EXPECT_EQ(cj["outside_bound"], 0);
  EXPECT_GT(cj["exact_seconds"].get<double>(), 0.0);
  EXPECT_LE(cj["max_error"].get<double>(), cj["bound"]["max"].get<double>());
  auto d = client().Get("/api/diff.png");
  ASSERT_TRUE(d);
  EXPECT_EQ(d->status, 200);
  // Undo: the image before, bit for bit.
  auto u = client().Post("/api/undo", "", "application/json");
  ASSERT_TRUE(u);
  ASSERT_EQ(u->status, 200) << u->body;
  EXPECT_EQ(image(), before);
  EXPECT_EQ(state()["edits"].size(), 0u);
}

TEST_F(Viewer, ConcurrentEditsAreSerialised) {
  const std::string before = image();
  std::vector<std::thread> ts;
  std::atomic<int> ok{0};
  for (int k = 0; k < 4; ++k)
    ts.emplace_back([&, k] {
      httplib::Client cl("127.0.0.1", port_);
      const std::string body = k % 2 ? R"({"op": "intensify", "classes": ["heart"], "factor": 2})"
                                     : R"({"op": "reduce", "classes": ["bone"], "factor": 0.5})";
      auto r = cl.Post("/api/edit", body, "application/json");
      if (r && r->status == 200) ++ok;
    });
  for (auto& t : ts) t.join();
  EXPECT_EQ(ok, 4);
  EXPECT_EQ(state()["edits"].size(), 4u);
  for (int k = 0; k < 4; ++k) {
    auto u = client().Post("/api/undo", "", "application/json");
    ASSERT_TRUE(u);
    EXPECT_EQ(u->status, 200);
  }
  EXPECT_EQ(image(), before);
}

TEST_F(Viewer, ARequestStopsTheRunningPreview) {
  // The preview of the scale-1 sloth from level 2 takes about 0.3 s: the
  // requests below come while it refines.
  auto r = client().Post("/api/reset", "", "application/json");
  ASSERT_TRUE(r);
  ASSERT_EQ(r->status, 200);
  auto cmp = client().Post("/api/compare", "", "application/json");
  ASSERT_TRUE(cmp);
  EXPECT_EQ(cmp->status, 400);
  EXPECT_NE(cmp->body.find("still refining"), std::string::npos) << cmp->body;
  auto e = client().Post("/api/edit", R"({"op": "intensify", "classes": ["heart"], "factor": 2})", "application/json");
  ASSERT_TRUE(e);
  ASSERT_EQ(e->status, 200) << e->body;
  const json s = state();
  EXPECT_EQ(s["progress"]["running"], false);
  EXPECT_EQ(s["progress"]["stopped_by"], "interrupted");
  EXPECT_LT(s["progress"]["fraction"].get<double>(), 1.0);
  // A refinement to the full data afterwards is a valid edit.
  auto f = client().Post("/api/edit", R"({"op": "refine"})", "application/json");
  ASSERT_TRUE(f);
  EXPECT_EQ(f->status, 200) << f->body;
  // Reset brings the first image back, preview finished, no edits.
  ASSERT_TRUE(client().Post("/api/reset", "", "application/json"));
  session_->wait_idle();
  EXPECT_EQ(state()["edits"].size(), 0u);
  EXPECT_EQ(state()["progress"]["stopped_by"], "level 0");
}

TEST_F(Viewer, ConfigureChangesMethodRateAndCamera) {
  for (const char* body : {R"({"method": "sb"})", R"({"method": "exact"})",
                           R"({"method": "vp", "rate": 4, "camera": {"type": "ortho", "view": [0.3, 0.2, 1]}})",
                           R"({"camera": {"type": "persp", "eye": [64, 98, -300], "target": [64, 98, 64], "fov": 30}})",
                           R"({"method": "vp", "rate": 8, "camera": "ortho-z"})"}) {
    SCOPED_TRACE(body);
    auto r = client().Post("/api/config", body, "application/json");
    ASSERT_TRUE(r);
    ASSERT_EQ(r->status, 200) << r->body;
    session_->wait_idle();
    const json s = state();
    EXPECT_EQ(s["progress"]["stopped_by"], "level 0");
    auto e = client().Post("/api/edit", R"({"op": "reduce", "classes": ["skin"], "factor": 0.25})", "application/json");
    ASSERT_TRUE(e);
    EXPECT_EQ(e->status, 200) << e->body;
  }
  EXPECT_EQ(state()["method"], "vp");
  EXPECT_EQ(state()["rate"], 8);
}

}  // namespace
