// kbref's conformance survey, Debian's ViSP (libvisp-dev 3.5): its Kannala–Brandt camera driven as
// its documentation says. vpCameraParameters::initProjWithKannalaBrandtDistortion(px, py, u0, v0,
// {k1..k4}); vpMeterPixelConversion::convertPoint (normalized x = X/Z, y = Y/Z → pixel) and
// vpPixelMeterConversion::convertPoint (pixel → x, y on the plane Z = 1). Pixel (0, 0) is the
// centre of the top-left pixel, as kbref's.
//
// stdin:  "fx fy cx cy k1 k2 k3 k4", then "forward N" and N lines "x y" (x = X/Z, y = Y/Z), then
//         "backward M" and M lines "u v".   stdout: N lines "u v", then M lines "x y" (%.17g).
// `visp_kb4 --probe` prints the API probes as JSON lines instead.
#include <visp3/core/vpCameraParameters.h>
#include <visp3/core/vpMeterPixelConversion.h>
#include <visp3/core/vpPixelMeterConversion.h>

#include <cmath>
#include <cstdio>
#include <exception>
#include <iostream>
#include <string>
#include <vector>

static vpCameraParameters camera(const std::vector<double> &c, const std::vector<double> &k)
{
  vpCameraParameters cam;
  cam.initProjWithKannalaBrandtDistortion(c[0], c[1], c[2], c[3], k);
  return cam;
}

static void probes()
{
  // the fisheye190_p9_kb4 camera's intrinsics rounded; what matters is each probe's behaviour
  std::vector<double> c = {236.0, 235.2, 511.7, 383.4};
  std::vector<double> k = {-0.035, -0.004, 0.0009, -6e-05};
  vpCameraParameters cam = camera(c, k);
  double u, v, x, y;
  vpMeterPixelConversion::convertPoint(cam, 0.0, 0.0, u, v);
  vpPixelMeterConversion::convertPoint(cam, c[2], c[3], x, y);
  std::printf("{\"implementation\": \"visp\", \"probe\": \"on-axis point\", \"result\": \"convertPoint(x = y = 0) → "
              "(%.17g, %.17g) (cx, cy = %.17g, %.17g); pixel (cx, cy) → x, y = (%.17g, %.17g)\"}\n",
              u, v, c[2], c[3], x, y);
  std::string what;
  try {
    vpCameraParameters bad = camera(c, std::vector<double>(k.begin(), k.begin() + 2));
    vpMeterPixelConversion::convertPoint(bad, 0.5, 0.25, u, v);
    char buf[300];
    std::snprintf(buf, sizeof buf, "accepted (the camera holds %zu coefficients); convertPoint(0.5, 0.25) → (%.17g, %.17g), "
                  "which reads k[2] and k[3] past the end of that vector", bad.getKannalaBrandtDistortionCoefficients().size(), u, v);
    what = buf;
  } catch (const std::exception &e) {
    what = std::string("refused: ") + e.what();
  }
  std::printf("{\"implementation\": \"visp\", \"probe\": \"unknown model name\", \"result\": \"a typed enum, no names; "
              "initProjWithKannalaBrandtDistortion with 2 coefficients instead of 4: %s\"}\n", what.c_str());
  std::printf("{\"implementation\": \"visp\", \"probe\": \"tolerance and ε options\", \"result\": \"none: 10 Newton "
              "steps to 1e-8, r_d clipped to [−π, π], the on-axis branch at r_d ≤ 1e-8 are fixed\"}\n");
}

int main(int argc, char **argv)
{
  if (argc > 1 && std::string(argv[1]) == "--probe") {
    probes();
    return 0;
  }
  std::vector<double> c(4), k(4);
  for (auto &x : c) std::cin >> x;
  for (auto &x : k) std::cin >> x;
  vpCameraParameters cam = camera(c, k);
  std::string tag;
  std::size_t n;
  std::cin >> tag >> n;
  for (std::size_t i = 0; i < n; ++i) {
    double x, y, u, v;
    std::cin >> x >> y;
    vpMeterPixelConversion::convertPoint(cam, x, y, u, v);
    std::printf("%.17g %.17g\n", u, v);
  }
  std::cin >> tag >> n;
  for (std::size_t i = 0; i < n; ++i) {
    double u, v, x, y;
    std::cin >> u >> v;
    vpPixelMeterConversion::convertPoint(cam, u, v, x, y);
    std::printf("%.17g %.17g\n", x, y);
  }
  return std::cin ? 0 : 2;
}
