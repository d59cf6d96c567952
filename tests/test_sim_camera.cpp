// A real GigE Vision client (Aravis) captures a simulated view over loopback.
#include <gtest/gtest.h>

#include <arv.h>

#include <numbers>

#include "sim/camera.hpp"
#include "sim/render.hpp"

using namespace scanpipe;
using namespace scanpipe::sim;

namespace {
Rig small_rig() {
  Rig r;
  r.camera.width = 320;
  r.camera.height = 240;
  r.camera.fx = r.camera.fy = 700;
  r.camera.cx = 159.5;
  r.camera.cy = 119.5;
  r.projector.width = 256;
  r.projector.height = 160;
  r.projector.fx = r.projector.fy = 500;
  r.projector.cx = 127.5;
  r.projector.cy = 79.5;
  r.projector.camera_from_projector.translation() = Eigen::Vector3d(100, 0, 0);
  r.projector.camera_from_projector.linear() = Eigen::AngleAxisd(-std::atan2(100.0, 500.0), Eigen::Vector3d::UnitY()).toRotationMatrix();
  r.patterns.width = 256;
  r.patterns.height = 160;
  r.turntable.angles_deg = {0, 20};
  return r;
}

struct GErrorCheck {
  GError* e = nullptr;
  ~GErrorCheck() {
    if (e) g_error_free(e);
  }
  void expect_ok(const char* what) {
    ASSERT_EQ(e, nullptr) << what << ": " << (e ? e->message : "");
  }
};
}  // namespace

TEST(SimCamera, ClientReceivesTheRenderedFramesInOrder) {
  const Rig rig = small_rig();
  const Renderer ren(rig, builtin_part());
  // Two fakes on one address collide (ARAVIS-NOTES.md): this is the only test that
  // serves one, and CTest runs it alone (RUN_SERIAL); the serial check below proves it.
  FakeCameraServer server(ren, "127.0.0.1", "SCANPIPE-TEST-1");
  GErrorCheck err;
  GInetAddress* addr = g_inet_address_new_from_string("127.0.0.1");
  ArvDevice* device = arv_gv_device_new(addr, addr, &err.e);
  g_object_unref(addr);
  err.expect_ok("open device");
  ArvCamera* cam = arv_camera_new_with_device(device, &err.e);
  err.expect_ok("camera");
  EXPECT_STREQ(arv_camera_get_device_serial_number(cam, &err.e), "SCANPIPE-TEST-1");  // not another test's fake
  gint x, y, w, h;
  arv_camera_get_region(cam, &x, &y, &w, &h, &err.e);
  EXPECT_EQ(w, 320);
  EXPECT_EQ(h, 240);
  arv_camera_set_trigger(cam, "Software", &err.e);
  err.expect_ok("trigger");
  const guint payload = arv_camera_get_payload(cam, &err.e);
  ArvStream* stream = arv_camera_create_stream(cam, nullptr, nullptr, &err.e);
  err.expect_ok("stream");
  if (g_object_class_find_property(G_OBJECT_GET_CLASS(stream), "frame-retention"))
    g_object_set(stream, "frame-retention", static_cast<guint>(1000000), nullptr);
  for (int i = 0; i < 4; ++i) arv_stream_push_buffer(stream, arv_buffer_new(payload, nullptr));
  arv_camera_start_acquisition(cam, &err.e);
  err.expect_ok("start");

  for (std::size_t view : {std::size_t{0}, std::size_t{1}}) {
    server.select_view(view);
    const std::size_t n = server.frames_per_view();
    ASSERT_GT(n, 20u);
    for (std::size_t f = 0; f < n; ++f) {
      ArvBuffer* buf = nullptr;
      // One trigger, one frame; re-trigger on a lost one (loaded machines drop ~1 in 200).
      for (int attempt = 0; attempt < 5 && !buf; ++attempt) {
        arv_camera_software_trigger(cam, &err.e);
        buf = arv_stream_timeout_pop_buffer(stream, 2000000);
        if (buf && arv_buffer_get_status(buf) != ARV_BUFFER_STATUS_SUCCESS) {
          arv_stream_push_buffer(stream, buf);
          buf = nullptr;
          ADD_FAILURE() << "frame " << f << " arrived damaged; a retry would skip a pattern";
        }
      }
      ASSERT_NE(buf, nullptr) << "view " << view << " frame " << f;
      size_t size = 0;
      const auto* data = static_cast<const std::uint8_t*>(arv_buffer_get_data(buf, &size));
      ASSERT_EQ(size, 320u * 240u);
      const auto& want = server.frame(f);
      std::size_t diff = 0;
      for (std::size_t k = 0; k < size; ++k) diff += data[k] != want[k];
      std::string match;  // on a mismatch: how far the frame is from each rendered one
      if (diff) {
        for (std::size_t g = 0; g < n; ++g) {
          std::size_t d2 = 0;
          for (std::size_t k = 0; k < size; ++k) d2 += data[k] != server.frame(g)[k];
          match += std::to_string(g) + ":" + std::to_string(d2) + " ";
        }
      }
      EXPECT_EQ(diff, 0u) << "view " << view << " frame " << f << " differs from the rendered frame; " << match;
      arv_stream_push_buffer(stream, buf);
    }
  }
  arv_camera_stop_acquisition(cam, &err.e);
  g_object_unref(stream);
  g_object_unref(cam);
  EXPECT_EQ(server.frames_served(), 2 * server.frames_per_view());
}
