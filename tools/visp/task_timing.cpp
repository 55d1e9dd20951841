// Speed reference for ViSP's IBVS task update, to set beside the Rust bench
// `cargo bench -p vservo-servo --bench task` (crates/servo/benches/task.rs).
//
// Scene: ViSP 3.5.0 tutorial-ibvs-4pts, as in ibvs_4pts.cpp (free-flying camera,
// 4 points of a 20 cm square = 8 point features, EYEINHAND_CAMERA,
// PSEUDO_INVERSE, lambda = 0.5, dt = 0.04 s, cdMo = (0,0,0.75; 0,0,0),
// cMo = (0.15,-0.1,1; thetaU 10deg,-10deg,50deg)).
//
// Timed cases (std::chrono::steady_clock; a case is `reps` batches of `batch`
// calls, one untimed warm-up batch first; reported: median, min and max of
// the batch means, in microseconds per call):
//
//   start_pose.<current|desired|mean>.control_law
//       vpServo::computeControlLaw() alone, the 4 current features being set
//       once in setup (what the Rust "task_update/8_features/<kind>" bench times:
//       Task::compute on features built in setup).
//   start_pose.<current|desired|mean>.create_and_control_law
//       4 x vpFeatureBuilder::create(vpFeaturePoint, vpPoint) from points
//       projected (vpPoint::track) once in setup, then computeControlLaw().
//   servo_run.current.create_and_control_law
//       the 700 steps of the tutorial run (recorded once, untimed, with
//       vpSimulatorCamera exactly as ibvs_4pts.cpp does), replayed in order and
//       wrapping around: per call, 4 x vpFeatureBuilder::create from the
//       projected points of step k, then computeControlLaw().
//   servo_run.current.create_only
//       the same loop without computeControlLaw(), to subtract.
//   servo_run.current.inline_*  (statistics over single steps, not batches)
//       the live replay (vpSimulatorCamera in the loop), each step's create and
//       computeControlLaw() timed on their own with steady_clock; median and
//       mean over `inline_runs` x 700 steps. clock_overhead_us is the cost of
//       one empty steady_clock::now() pair, included in each inline figure.
//
// Usage: task_timing [--reps N] [--batch N] [--inline-runs N] [--steps N]
// Prints one JSON object on stdout.

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

#include <visp3/core/vpConfig.h>
#include <visp3/core/vpHomogeneousMatrix.h>
#include <visp3/core/vpMath.h>
#include <visp3/core/vpPoint.h>
#include <visp3/robot/vpSimulatorCamera.h>
#include <visp3/visual_features/vpFeatureBuilder.h>
#include <visp3/visual_features/vpFeaturePoint.h>
#include <visp3/vs/vpServo.h>

#define STR_(x) #x
#define STR(x) STR_(x)
#ifndef TT_BUILD_TYPE
#define TT_BUILD_TYPE unknown
#endif
#ifndef TT_CXX_FLAGS
#define TT_CXX_FLAGS unknown
#endif

namespace
{
typedef std::chrono::steady_clock Clock;
const unsigned int npts = 4;
const double dt = 0.04;
volatile double g_sink = 0; // keeps every result observable

struct Options {
  unsigned int reps = 101;
  unsigned int batch = 1000;
  unsigned int inline_runs = 20;
  unsigned int steps = 700;
};

void usage(const char *prog, int code)
{
  std::fprintf(code ? stderr : stdout,
               "usage: %s [--reps N (101)] [--batch N (1000)] [--inline-runs N (20)] [--steps N (700)]\n"
               "Times vpServo::computeControlLaw (IBVS, 4 points) and prints JSON on stdout.\n",
               prog);
  std::exit(code);
}

Options parse(int argc, char **argv)
{
  Options o;
  for (int i = 1; i < argc; i++) {
    std::string a = argv[i];
    if (a == "--help" || a == "-h")
      usage(argv[0], 0);
    if (i + 1 >= argc)
      usage(argv[0], 2);
    const int n = std::atoi(argv[++i]);
    if (n <= 0)
      usage(argv[0], 2);
    if (a == "--reps")
      o.reps = static_cast<unsigned int>(n);
    else if (a == "--batch")
      o.batch = static_cast<unsigned int>(n);
    else if (a == "--inline-runs")
      o.inline_runs = static_cast<unsigned int>(n);
    else if (a == "--steps")
      o.steps = static_cast<unsigned int>(n);
    else
      usage(argv[0], 2);
  }
  return o;
}

struct Stats {
  double median, min, max, mean;
};

Stats stats(std::vector<double> x)
{
  Stats s;
  std::sort(x.begin(), x.end());
  const size_t n = x.size();
  s.median = (n % 2) ? x[n / 2] : 0.5 * (x[n / 2 - 1] + x[n / 2]);
  s.min = x.front();
  s.max = x.back();
  double sum = 0;
  for (size_t i = 0; i < n; i++)
    sum += x[i];
  s.mean = sum / n;
  return s;
}

double us(Clock::duration d) { return std::chrono::duration<double, std::micro>(d).count(); }

// One untimed warm-up batch, then `reps` timed batches of `batch` calls of f().
template <class F> Stats time_batches(F &f, const Options &o)
{
  for (unsigned int j = 0; j < o.batch; j++)
    f();
  std::vector<double> means;
  means.reserve(o.reps);
  for (unsigned int r = 0; r < o.reps; r++) {
    const Clock::time_point t0 = Clock::now();
    for (unsigned int j = 0; j < o.batch; j++)
      f();
    const Clock::time_point t1 = Clock::now();
    means.push_back(us(t1 - t0) / o.batch);
  }
  return stats(means);
}

std::string json_stats(const Stats &s, bool with_mean = false)
{
  char buf[200];
  if (with_mean)
    std::snprintf(buf, sizeof(buf), "{\"median_us\": %.4f, \"mean_us\": %.4f, \"min_us\": %.4f, \"max_us\": %.4f}",
                  s.median, s.mean, s.min, s.max);
  else
    std::snprintf(buf, sizeof(buf), "{\"median_us\": %.4f, \"min_us\": %.4f, \"max_us\": %.4f}", s.median, s.min,
                  s.max);
  return buf;
}

std::string json_vec(const vpColVector &v)
{
  std::string s = "[";
  char buf[40];
  for (unsigned int i = 0; i < v.size(); i++) {
    std::snprintf(buf, sizeof(buf), "%s%.17g", i ? ", " : "", v[i]);
    s += buf;
  }
  return s + "]";
}

// The tutorial's scene: object points, desired and start poses.
struct Scene {
  vpHomogeneousMatrix cdMo, cMo0;
  vpPoint point[npts];
  Scene() : cdMo(0, 0, 0.75, 0, 0, 0), cMo0(0.15, -0.1, 1., vpMath::rad(10), vpMath::rad(-10), vpMath::rad(50))
  {
    const double half = 0.1;
    const double corners[npts][2] = {{-half, -half}, {half, -half}, {half, half}, {-half, half}};
    for (unsigned int i = 0; i < npts; i++)
      point[i].setWorldCoordinates(corners[i][0], corners[i][1], 0);
  }
};

// A task as in ibvs_4pts.cpp; p/pd must outlive it (vpServo keeps pointers).
void setup_task(vpServo &task, vpServo::vpServoIteractionMatrixType itype, Scene &sc, vpFeaturePoint *p,
                vpFeaturePoint *pd)
{
  task.setServo(vpServo::EYEINHAND_CAMERA);
  task.setInteractionMatrixType(itype, vpServo::PSEUDO_INVERSE);
  task.setLambda(0.5);
  for (unsigned int i = 0; i < npts; i++) {
    sc.point[i].track(sc.cdMo);
    vpFeatureBuilder::create(pd[i], sc.point[i]);
    sc.point[i].track(sc.cMo0);
    vpFeatureBuilder::create(p[i], sc.point[i]);
    task.addFeature(p[i], pd[i]);
  }
}

struct ControlLaw {
  vpServo &task;
  void operator()() { g_sink = g_sink + task.computeControlLaw()[5]; }
};

struct CreateAndControlLaw {
  vpServo &task;
  vpFeaturePoint *p;
  const vpPoint *pts;
  void operator()()
  {
    for (unsigned int i = 0; i < npts; i++)
      vpFeatureBuilder::create(p[i], pts[i]);
    g_sink = g_sink + task.computeControlLaw()[5];
  }
};

struct SequenceStep {
  vpServo *task; // NULL: create only
  vpFeaturePoint *p;
  const std::vector<vpPoint> &seq; // steps x npts projected points
  size_t k, steps;
  void operator()()
  {
    const vpPoint *pts = &seq[k * npts];
    for (unsigned int i = 0; i < npts; i++)
      vpFeatureBuilder::create(p[i], pts[i]);
    if (task)
      g_sink = g_sink + task->computeControlLaw()[5];
    else
      g_sink = g_sink + p[npts - 1].get_y();
    k = (k + 1) % steps;
  }
};

struct Replay {
  std::vector<vpPoint> seq; // projected points before each step
  int first_below;          // first step with ||e|| < 1e-6
  double final_norm_e;
  std::vector<double> t_create, t_law, t_both; // per step, us (inline timing only)
};

// The tutorial loop of ibvs_4pts.cpp (CURRENT, lambda 0.5): robot pose -> cMo
// -> track -> create -> computeControlLaw -> vpSimulatorCamera::setVelocity.
void replay(unsigned int steps, bool timed, Replay &out)
{
  Scene sc;
  vpServo task;
  vpFeaturePoint p[npts], pd[npts];
  setup_task(task, vpServo::CURRENT, sc, p, pd);
  vpSimulatorCamera robot;
  robot.setSamplingTime(dt);
  vpHomogeneousMatrix wMc = robot.getPosition();
  const vpHomogeneousMatrix wMo = wMc * sc.cMo0;
  out.first_below = -1;
  for (unsigned int k = 0; k < steps; k++) {
    robot.getPosition(wMc);
    const vpHomogeneousMatrix cMo = wMc.inverse() * wMo;
    for (unsigned int i = 0; i < npts; i++)
      sc.point[i].track(cMo);
    if (!timed)
      out.seq.insert(out.seq.end(), sc.point, sc.point + npts);
    const Clock::time_point t0 = Clock::now();
    for (unsigned int i = 0; i < npts; i++)
      vpFeatureBuilder::create(p[i], sc.point[i]);
    const Clock::time_point t1 = Clock::now();
    const vpColVector v = task.computeControlLaw();
    const Clock::time_point t2 = Clock::now();
    if (timed) {
      out.t_create.push_back(us(t1 - t0));
      out.t_law.push_back(us(t2 - t1));
      out.t_both.push_back(us(t2 - t0));
    }
    const double norm_e = std::sqrt(task.getError().sumSquare());
    if (out.first_below < 0 && norm_e < 1e-6)
      out.first_below = static_cast<int>(k);
    out.final_norm_e = norm_e;
    robot.setVelocity(vpRobot::CAMERA_FRAME, v);
  }
  task.kill();
}
} // namespace

int main(int argc, char **argv)
{
  const Options opt = parse(argc, argv);
  std::string json = "{\n";
  char buf[512];
  try {
    std::snprintf(buf, sizeof(buf),
                  "  \"visp_version\": \"%s\", \"compiler\": \"g++ %s\", \"build_type\": \"%s\", \"cxx_flags\": \"%s\",\n"
                  "  \"reps\": %u, \"batch\": %u, \"inline_runs\": %u, \"steps\": %u,\n"
                  "  \"statistic\": \"median/min/max over reps of the batch mean, microseconds per call\",\n",
                  STR(VISP_VERSION), __VERSION__, STR(TT_BUILD_TYPE), STR(TT_CXX_FLAGS), opt.reps, opt.batch,
                  opt.inline_runs, opt.steps);
    json += buf;

    // (a) Fixed start pose.
    json += "  \"start_pose\": {\n";
    const vpServo::vpServoIteractionMatrixType itypes[3] = {vpServo::CURRENT, vpServo::DESIRED, vpServo::MEAN};
    const char *names[3] = {"current", "desired", "mean"};
    for (int c = 0; c < 3; c++) {
      Scene sc;
      vpServo task;
      vpFeaturePoint p[npts], pd[npts];
      setup_task(task, itypes[c], sc, p, pd); // leaves sc.point[] projected at cMo0
      const vpColVector v0 = task.computeControlLaw();
      ControlLaw law = {task};
      const Stats s_law = time_batches(law, opt);
      CreateAndControlLaw both = {task, p, sc.point};
      const Stats s_both = time_batches(both, opt);
      const vpColVector v1 = task.computeControlLaw();
      if (v1 != v0) {
        std::fprintf(stderr, "%s: the velocity changed between calls\n", names[c]);
        return 1;
      }
      json += std::string("    \"") + names[c] + "\": {\"control_law\": " + json_stats(s_law) +
              ",\n      \"create_and_control_law\": " + json_stats(s_both) + ",\n      \"v\": " + json_vec(v0) + "}" +
              (c < 2 ? ",\n" : "\n");
      task.kill();
    }
    json += "  },\n";

    // (b) Along the tutorial run.
    Replay rec;
    replay(opt.steps, false, rec);
    {
      Scene sc;
      vpServo task;
      vpFeaturePoint p[npts], pd[npts];
      setup_task(task, vpServo::CURRENT, sc, p, pd);
      SequenceStep both = {&task, p, rec.seq, 0, opt.steps};
      const Stats s_both = time_batches(both, opt);
      SequenceStep create = {NULL, p, rec.seq, 0, opt.steps};
      const Stats s_create = time_batches(create, opt);
      task.kill();

      Replay inl;
      for (unsigned int r = 0; r < opt.inline_runs; r++)
        replay(opt.steps, true, inl);
      std::vector<double> empty;
      empty.reserve(100000);
      for (int j = 0; j < 100000; j++) {
        const Clock::time_point t0 = Clock::now();
        const Clock::time_point t1 = Clock::now();
        empty.push_back(us(t1 - t0));
      }
      std::snprintf(buf, sizeof(buf),
                    "  \"servo_run\": {\"current\": {\n"
                    "    \"first_step_norm_e_below_1e-6\": %d, \"final_norm_e\": %.3g,\n",
                    rec.first_below, rec.final_norm_e);
      json += buf;
      json += "    \"create_and_control_law\": " + json_stats(s_both) + ",\n";
      json += "    \"create_only\": " + json_stats(s_create) + ",\n";
      json += "    \"inline_control_law\": " + json_stats(stats(inl.t_law), true) + ",\n";
      json += "    \"inline_create\": " + json_stats(stats(inl.t_create), true) + ",\n";
      json += "    \"inline_create_and_control_law\": " + json_stats(stats(inl.t_both), true) + ",\n";
      std::snprintf(buf, sizeof(buf), "    \"clock_overhead_us\": %.4f}}\n", stats(empty).median);
      json += buf;
    }
  } catch (const vpException &e) {
    std::fprintf(stderr, "ViSP exception: %s\n", e.getMessage());
    return 1;
  }
  json += "}\n";
  std::fputs(json.c_str(), stdout);
  return g_sink == 12345.678 ? 3 : 0;
}
