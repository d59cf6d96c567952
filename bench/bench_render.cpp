// Rendering speed of the virtual rig on one core: the geometry pass of a 1280 x 1024 view
// of the built-in part (~113k triangles) and each further pattern frame, against two
// baselines measured in the same run: encoding the frame as PNG (what recording it costs)
// and a camera delivering frames at 30 fps (what the rig replaces).
#include <omp.h>

#include <cstdio>
#include <filesystem>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "bench_common.hpp"
#include "core/io.hpp"
#include "core/memory.hpp"
#include "sim/render.hpp"

using namespace scanpipe;

int main() {
  scanpipe::keep_freed_memory();  // as the scanpipe command does
  omp_set_num_threads(1);
  sim::Rig rig;  // defaults: 1280 x 1024 camera, 1280 x 800 projector
  rig.projector.camera_from_projector.translation() = Eigen::Vector3d(150, 0, 0);
  rig.projector.camera_from_projector.linear() = Eigen::AngleAxisd(-0.29, Eigen::Vector3d::UnitY()).toRotationMatrix();
  rig.camera.fx = rig.camera.fy = 3000;
  rig.camera.k1 = -0.08;
  // The built-in part (it fills about a fifth of the frame), then CGAL's bunny scaled to
  // fill most of it: more surface pixels per view.
  auto run = [&](const char* name, Mesh scene) {
    const sim::Renderer ren(rig, std::move(scene));
    sim::ViewGeometry g;
    const double t_first = bench::median_seconds(1, [&] { ren.geometry(0, g); });
    const double t_geom = bench::median_seconds(5, [&] { ren.geometry(0, g); });  // later views reuse memory
    const auto frames = pattern_frames(rig.patterns);
    std::vector<std::uint16_t> img;
    // Every frame of the set (white, black, Gray bits, phase steps), the mean of three passes.
    const double t_set = bench::median_seconds(3, [&] {
      for (std::size_t f = 0; f < frames.size(); ++f) ren.shade(g, frames[f], 0, f, img);
    });
    const double t_shade = t_set / static_cast<double>(frames.size());
    cv::Mat m(rig.camera.height, rig.camera.width, CV_8U);
    for (std::size_t i = 0; i < img.size(); ++i) m.data[i] = static_cast<std::uint8_t>(img[i]);
    std::vector<std::uint8_t> png;
    const double t_png = bench::median_seconds(5, [&] { cv::imencode(".png", m, png, {cv::IMWRITE_PNG_COMPRESSION, 1}); });
    const double n = static_cast<double>(frames.size());
    std::size_t surface = 0;
    for (const auto& c : g.centre) surface += c.hit;
    std::printf("1280 x 1024 view of %s (%zu triangles, %.0f%% of the pixels on it), one thread, %zu pattern frames\n", name,
                ren.scene().triangles.size(), 100.0 * static_cast<double>(surface) / static_cast<double>(g.centre.size()), frames.size());
    std::printf("  geometry pass            %8.1f ms (target: well under 100 ms; the first view, allocating: %.1f ms)\n", 1e3 * t_geom,
                1e3 * t_first);
    std::printf("  shading one frame        %8.1f ms (target: under 10 ms; the mean over the set's frames)\n", 1e3 * t_shade);
    std::printf("  PNG encode of a frame    %8.1f ms   shading / PNG = %.2f\n", 1e3 * t_png, t_shade / t_png);
    std::printf("  whole view               %8.1f ms   vs a 30 fps camera capturing it (%.0f ms): %.2fx faster\n",
                1e3 * (t_geom + n * t_shade), 1e3 * n / 30, (n / 30) / (t_geom + n * t_shade));
  };
  run("the built-in part", sim::builtin_part());
  const std::string bunny = bench::data_file("meshes/bunny00.off");
  if (std::filesystem::exists(bunny)) {
    Mesh m = read_mesh(bunny);
    const BoundingBox box = bounding_box(m.vertices.positions);
    const Eigen::Vector3d centre = 0.5 * (box.min + box.max);
    // 160 mm across, centred on the turntable, facing the camera.
    for (auto& p : m.vertices.positions) p = (p - centre) * (160 / box.diagonal());
    run("CGAL's bunny", std::move(m));
  } else {
    std::printf("(no %s: run scripts/setup.sh for CGAL's meshes)\n", bunny.c_str());
  }
  return 0;
}
