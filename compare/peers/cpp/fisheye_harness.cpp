// kbref C++ harness: runs Debian's libopencv (cv::fisheye) on numbers read from stdin.
//
// Usage:  kbref_ocv_harness project   < input      (prints u v per point)
//         kbref_ocv_harness undistort < input      (prints x y per pixel, normalised)
//         kbref_ocv_harness version                (prints CV_VERSION)
// Input (whitespace separated): fx fy cx cy  k1 k2 k3 k4  N  then N rows of
// "X Y Z" (project) or "u v" (undistort). Output uses %.17g, one row per input row.
// The adapter compare/opencv_fisheye.py writes the input and parses the output; no
// conversion or maths lives here beyond the OpenCV call itself.
#include <opencv2/core.hpp>
#include <opencv2/calib3d.hpp>
#include <cstdio>
#include <iostream>
#include <string>
#include <vector>

static int fail(const std::string &msg) {
    std::fprintf(stderr, "kbref_ocv_harness: %s\n", msg.c_str());
    return 2;
}

int main(int argc, char **argv) {
    if (argc != 2) return fail("usage: kbref_ocv_harness project|undistort|version");
    const std::string mode = argv[1];
    if (mode == "version") { std::printf("%s\n", CV_VERSION); return 0; }
    double fx, fy, cx, cy, k1, k2, k3, k4;
    long n;
    if (!(std::cin >> fx >> fy >> cx >> cy >> k1 >> k2 >> k3 >> k4 >> n) || n < 0)
        return fail("bad header: expected fx fy cx cy k1 k2 k3 k4 N");
    cv::Matx33d K(fx, 0, cx, 0, fy, cy, 0, 0, 1);
    cv::Vec4d D(k1, k2, k3, k4);
    if (mode == "project") {
        std::vector<cv::Point3d> X(n);
        for (long i = 0; i < n; ++i)
            if (!(std::cin >> X[i].x >> X[i].y >> X[i].z)) return fail("short point list");
        std::vector<cv::Point2d> uv;
        if (n > 0) cv::fisheye::projectPoints(X, uv, cv::Vec3d(0, 0, 0), cv::Vec3d(0, 0, 0), K, D);
        for (const auto &p : uv) std::printf("%.17g %.17g\n", p.x, p.y);
    } else if (mode == "undistort") {
        std::vector<cv::Point2d> uv(n), xy;
        for (long i = 0; i < n; ++i)
            if (!(std::cin >> uv[i].x >> uv[i].y)) return fail("short pixel list");
        if (n > 0) cv::fisheye::undistortPoints(uv, xy, K, D);
        for (const auto &p : xy) std::printf("%.17g %.17g\n", p.x, p.y);
    } else {
        return fail("unknown mode '" + mode + "'");
    }
    return 0;
}
