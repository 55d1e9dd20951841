// Reference run of ViSP's tutorial-ibvs-4pts scenario (free-flying camera,
// vpSimulatorCamera), printing every iteration as CSV so that the Rust
// reimplementation in crates/servo can be checked against it.
//
// Usage:
//   ibvs_4pts --out FILE [--interaction current|desired|mean] [--lambda L]
//             [--adaptive L0 LINF SLOPE0] [--continuous MU] [--iters N]
//             [--dt DT]
//
// Each data row k (0-based) holds:
//   iter, t = k*dt,
//   e0..e7     task error e = s - s* used at iteration k (task.getError()),
//   v0..v5     velocity returned by computeControlLaw (camera frame),
//   vs0..vs5   velocity actually applied by vpSimulatorCamera (after its
//              saturation; recomputed with vpRobot::saturateVelocities and
//              checked bit-for-bit against the pose the simulator produced),
//   norm_e     ||e||_2 = sqrt(task.getError().sumSquare()),
//   wMc_t*, wMc_tu*  camera pose after applying vs for dt (translation, theta-u),
//   x0,y0,...,x3,y3  current features s at iteration k,
//   lambda     gain value used at iteration k (vpAdaptiveGain::getLastValue).

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

#include <visp3/core/vpConfig.h>
#include <visp3/core/vpExponentialMap.h>
#include <visp3/core/vpHomogeneousMatrix.h>
#include <visp3/core/vpMath.h>
#include <visp3/core/vpPoint.h>
#include <visp3/core/vpThetaUVector.h>
#include <visp3/robot/vpRobot.h>
#include <visp3/robot/vpSimulatorCamera.h>
#include <visp3/visual_features/vpFeatureBuilder.h>
#include <visp3/visual_features/vpFeaturePoint.h>
#include <visp3/vs/vpAdaptiveGain.h>
#include <visp3/vs/vpServo.h>

#define STR_(x) #x
#define STR(x) STR_(x)

namespace
{
struct Options {
  std::string out;
  std::string interaction = "current";
  double lambda = 0.5;
  bool adaptive = false;
  double l0 = 4.0, linf = 0.4, slope0 = 30.0;
  bool continuous = false;
  double mu = 4.0;
  unsigned int iters = 200;
  double dt = 0.04;
};

void usage(const char *prog)
{
  std::fprintf(stderr,
               "usage: %s --out FILE [--interaction current|desired|mean] [--lambda L]\n"
               "          [--adaptive L0 LINF SLOPE0] [--continuous MU] [--iters N] [--dt DT]\n",
               prog);
  std::exit(2);
}

Options parse(int argc, char **argv)
{
  Options o;
  for (int i = 1; i < argc; i++) {
    std::string a = argv[i];
    auto need = [&](int n) {
      if (i + n >= argc)
        usage(argv[0]);
    };
    if (a == "--out") {
      need(1);
      o.out = argv[++i];
    } else if (a == "--interaction") {
      need(1);
      o.interaction = argv[++i];
    } else if (a == "--lambda") {
      need(1);
      o.lambda = std::atof(argv[++i]);
    } else if (a == "--adaptive") {
      need(3);
      o.adaptive = true;
      o.l0 = std::atof(argv[++i]);
      o.linf = std::atof(argv[++i]);
      o.slope0 = std::atof(argv[++i]);
    } else if (a == "--continuous") {
      need(1);
      o.continuous = true;
      o.mu = std::atof(argv[++i]);
    } else if (a == "--iters") {
      need(1);
      o.iters = static_cast<unsigned int>(std::atoi(argv[++i]));
    } else if (a == "--dt") {
      need(1);
      o.dt = std::atof(argv[++i]);
    } else {
      usage(argv[0]);
    }
  }
  if (o.out.empty())
    usage(argv[0]);
  return o;
}

bool same_pose(const vpHomogeneousMatrix &a, const vpHomogeneousMatrix &b)
{
  for (unsigned int i = 0; i < 4; i++)
    for (unsigned int j = 0; j < 4; j++)
      if (a[i][j] != b[i][j])
        return false;
  return true;
}
} // namespace

int main(int argc, char **argv)
{
  const Options opt = parse(argc, argv);
  const unsigned int npts = 4;

  try {
    // Scene of the tutorial: 20 cm square, desired pose 75 cm in front of it.
    vpHomogeneousMatrix cdMo(0, 0, 0.75, 0, 0, 0);
    vpHomogeneousMatrix cMo(0.15, -0.1, 1., vpMath::rad(10), vpMath::rad(-10), vpMath::rad(50));

    vpPoint point[npts];
    const double half = 0.1;
    const double corners[npts][2] = {{-half, -half}, {half, -half}, {half, half}, {-half, half}};
    for (unsigned int i = 0; i < npts; i++)
      point[i].setWorldCoordinates(corners[i][0], corners[i][1], 0);

    vpServo task;
    task.setServo(vpServo::EYEINHAND_CAMERA);
    vpServo::vpServoIteractionMatrixType itype;
    const char *itype_name;
    if (opt.interaction == "current") {
      itype = vpServo::CURRENT;
      itype_name = "CURRENT";
    } else if (opt.interaction == "desired") {
      itype = vpServo::DESIRED;
      itype_name = "DESIRED";
    } else if (opt.interaction == "mean") {
      itype = vpServo::MEAN;
      itype_name = "MEAN";
    } else {
      usage(argv[0]);
      return 2;
    }
    task.setInteractionMatrixType(itype, vpServo::PSEUDO_INVERSE);
    if (opt.adaptive)
      task.setLambda(vpAdaptiveGain(opt.l0, opt.linf, opt.slope0));
    else
      task.setLambda(opt.lambda);
    if (opt.continuous)
      task.setMu(opt.mu);

    vpFeaturePoint p[npts], pd[npts];
    for (unsigned int i = 0; i < npts; i++) {
      point[i].track(cdMo);
      vpFeatureBuilder::create(pd[i], point[i]);
      point[i].track(cMo);
      vpFeatureBuilder::create(p[i], point[i]);
      task.addFeature(p[i], pd[i]);
    }

    vpSimulatorCamera robot;
    robot.setSamplingTime(opt.dt);
    vpHomogeneousMatrix wMc = robot.getPosition();
    vpHomogeneousMatrix wMo = wMc * cMo;

    vpColVector v_max(6);
    for (unsigned int i = 0; i < 3; i++)
      v_max[i] = robot.getMaxTranslationVelocity();
    for (unsigned int i = 3; i < 6; i++)
      v_max[i] = robot.getMaxRotationVelocity();

    std::vector<std::string> rows;
    int first_below = -1;
    unsigned int n_saturated = 0;
    char buf[64];

    for (unsigned int iter = 0; iter < opt.iters; iter++) {
      robot.getPosition(wMc);
      cMo = wMc.inverse() * wMo;
      for (unsigned int i = 0; i < npts; i++) {
        point[i].track(cMo);
        vpFeatureBuilder::create(p[i], point[i]);
      }

      const double t = iter * opt.dt;
      vpColVector v = opt.continuous ? task.computeControlLaw(t) : task.computeControlLaw();
      const double gain = task.lambda.getLastValue();

      const vpHomogeneousMatrix wMc_before = robot.getPosition();
      robot.setVelocity(vpRobot::CAMERA_FRAME, v);
      const vpHomogeneousMatrix wMc_after = robot.getPosition();

      // Velocity the simulator applied: same saturation as in
      // vpSimulatorCamera::setVelocity(); check it reproduces the new pose.
      vpColVector vs = vpRobot::saturateVelocities(v, v_max, false);
      if (!same_pose(wMc_before * vpExponentialMap::direct(vs, robot.getSamplingTime()), wMc_after)) {
        std::fprintf(stderr, "iteration %u: applied velocity could not be reproduced\n", iter);
        return 1;
      }
      for (unsigned int i = 0; i < 6; i++)
        if (vs[i] != v[i]) {
          n_saturated++;
          break;
        }

      const vpColVector e = task.getError();
      const double norm_e = std::sqrt(e.sumSquare());
      if (first_below < 0 && norm_e < 1e-6)
        first_below = static_cast<int>(iter);

      vpTranslationVector wtc = wMc_after.getTranslationVector();
      vpThetaUVector wtuc = wMc_after.getThetaUVector();

      std::string row;
      auto put = [&](double x) {
        std::snprintf(buf, sizeof(buf), ",%.17g", x);
        row += buf;
      };
      std::snprintf(buf, sizeof(buf), "%u", iter);
      row += buf;
      put(t);
      for (unsigned int i = 0; i < e.size(); i++)
        put(e[i]);
      for (unsigned int i = 0; i < 6; i++)
        put(v[i]);
      for (unsigned int i = 0; i < 6; i++)
        put(vs[i]);
      put(norm_e);
      for (unsigned int i = 0; i < 3; i++)
        put(wtc[i]);
      for (unsigned int i = 0; i < 3; i++)
        put(wtuc[i]);
      for (unsigned int i = 0; i < npts; i++) {
        put(p[i].get_x());
        put(p[i].get_y());
      }
      put(gain);
      rows.push_back(row);
    }

    FILE *f = std::fopen(opt.out.c_str(), "w");
    if (!f) {
      std::perror(opt.out.c_str());
      return 1;
    }
    std::fprintf(f, "# ViSP %s tutorial-ibvs-4pts; interaction=%s; inversion=PSEUDO_INVERSE (threshold %.17g);",
                 STR(VISP_VERSION), itype_name, task.getPseudoInverseThreshold());
    if (opt.adaptive)
      std::fprintf(f, " lambda=adaptive(l0=%.17g,linf=%.17g,slope0=%.17g);", opt.l0, opt.linf, opt.slope0);
    else
      std::fprintf(f, " lambda=%.17g;", opt.lambda);
    if (opt.continuous)
      std::fprintf(f, " control=continuous(mu=%.17g,t=iter*dt);", opt.mu);
    else
      std::fprintf(f, " control=classic;");
    std::fprintf(f, " dt=%.17g; vmax=%.17g m/s; wmax=%.17g rad/s; saturated_iters=%u; iters=%u;"
                    " first_iter_norm_e_below_1e-6=%d\n",
                 opt.dt, v_max[0], v_max[3], n_saturated, opt.iters, first_below);
    std::fprintf(f, "iter,t");
    for (unsigned int i = 0; i < 2 * npts; i++)
      std::fprintf(f, ",e%u", i);
    for (unsigned int i = 0; i < 6; i++)
      std::fprintf(f, ",v%u", i);
    for (unsigned int i = 0; i < 6; i++)
      std::fprintf(f, ",vs%u", i);
    std::fprintf(f, ",norm_e,wMc_tx,wMc_ty,wMc_tz,wMc_tux,wMc_tuy,wMc_tuz");
    for (unsigned int i = 0; i < npts; i++)
      std::fprintf(f, ",x%u,y%u", i, i);
    std::fprintf(f, ",lambda\n");
    for (const std::string &r : rows)
      std::fprintf(f, "%s\n", r.c_str());
    std::fclose(f);

    std::fprintf(stderr, "%s: %s first ||e||<1e-6 at iter %d, %u saturated iterations, final ||e||=%.3g\n",
                 opt.out.c_str(), itype_name, first_below, n_saturated,
                 std::sqrt(task.getError().sumSquare()));
  } catch (const vpException &e) {
    std::fprintf(stderr, "ViSP exception: %s\n", e.getMessage());
    return 1;
  }
  return 0;
}
