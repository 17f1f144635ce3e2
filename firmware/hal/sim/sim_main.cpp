// fivebar-sim: the firmware core + the simulated HAL + the plant, behind a
// pseudo-terminal.  Usage and the stdin protocol: firmware/hal/sim/README.md.
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <poll.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#if defined(__has_include)
#if __has_include("fivebar/firmware.h")
#include "fivebar/firmware.h"
#define FIVEBAR_HAVE_FIRMWARE_H 1
#endif
#endif
#ifndef FIVEBAR_HAVE_FIRMWARE_H
namespace fivebar {
void fw_init();
void fw_tick();
void fw_poll();
}  // namespace fivebar
#endif

#include "plant/mpu6050.h"
#include "plant/plant.h"
#include "sim_hal.h"
#include "pty_speed.h"

namespace {

const double kDeg = 3.14159265358979323846 / 180.0;
const double kZeroTheta1Deg = 153.55;  // power-on pose (paper 3.3, Table 1)
const double kZeroTheta2Deg = 83.07;

const char kUsage[] =
    "usage: fivebar-sim [--lockstep | --realtime] [--baud N] [--port-file FILE]\n"
    "                   [--truth FILE] [--eeprom FILE] [--seed N] [--plant FILE]\n"
    "                   [--ticks N] [--watchdog-ms N] [--loopback] [--strict-baud]\n"
    "\n"
    "The fivebar firmware core on a simulated device behind a pseudo-terminal.\n"
    "Prints 'PORT <path>' first on stdout; open that path with pyserial.\n"
    "  --realtime       paced to the wall clock at 1 kHz (default)\n"
    "  --lockstep       time advances only on stdin 'step N' (answers 'ok <tick>')\n"
    "  --baud N         force the modelled UART rate: baud/10/1000 bytes per tick each way (default:\n"
    "                   the rate the firmware sets, 250000 unless its EEPROM stores another)\n"
    "  --strict-baud    garble the bytes both ways while the host's pty baud differs from the UART's\n"
    "  --port-file F    also write the pty path to F\n"
    "  --truth F        write the plant's true state every tick (CSV, header line)\n"
    "  --eeprom F       persist the 1 KB EEPROM in F across runs\n"
    "  --seed N         IMU noise seed (default: host/fivebar_host/data/plant_params.json)\n"
    "  --plant F        JSON object of plant parameter overrides {\"finger_k_N_per_mm\": 0.1, ...}\n"
    "  --ticks N        exit after N ticks (realtime) \n"
    "  --watchdog-ms N  reset the core if it does not call watchdog_kick() for N ms (default off)\n"
    "  --loopback       HAL diagnostic: bytes from the pty are echoed back, the core sees none\n"
    "stdin: step N | quit | set NAME VALUE | get NAME | inject WHAT [ARGS] | pose T1 T2 | state | stats | nv ADDR [V]\n"
    "example: fivebar-sim --lockstep --port-file /tmp/fivebar.port\n";

struct Options {
  bool lockstep = false;
  long baud = 0;  // 0: follow the firmware's hal::serial_set_baud
  bool strict_baud = false;
  const char* port_file = nullptr;
  const char* truth = nullptr;
  const char* eeprom = nullptr;
  const char* plant_file = nullptr;
  long seed = -1;
  long max_ticks = -1;
  long watchdog_ms = 0;
  bool loopback = false;
};

volatile sig_atomic_t g_stop = 0;
void on_signal(int) { g_stop = 1; }

[[noreturn]] void die(const char* msg, const char* arg = "") {
  fprintf(stderr, "fivebar-sim: %s%s\n", msg, arg);
  exit(2);
}

bool parse_long(const char* s, long* out) {
  char* end = nullptr;
  errno = 0;
  const long v = strtol(s, &end, 10);
  if (errno || end == s || *end) return false;
  *out = v;
  return true;
}

Options parse_args(int argc, char** argv) {
  Options o;
  for (int i = 1; i < argc; ++i) {
    const char* a = argv[i];
    auto need = [&](const char* name) -> const char* {
      if (i + 1 >= argc) die("missing value for ", name);
      return argv[++i];
    };
    if (!strcmp(a, "--help") || !strcmp(a, "-h")) {
      fputs(kUsage, stdout);
      exit(0);
    } else if (!strcmp(a, "--lockstep")) {
      o.lockstep = true;
    } else if (!strcmp(a, "--realtime")) {
      o.lockstep = false;
    } else if (!strcmp(a, "--loopback")) {
      o.loopback = true;
    } else if (!strcmp(a, "--strict-baud")) {
      o.strict_baud = true;
    } else if (!strcmp(a, "--baud")) {
      if (!parse_long(need(a), &o.baud) || o.baud < 1200 || o.baud > 10000000) die("bad --baud (1200..10000000): ", argv[i]);
    } else if (!strcmp(a, "--port-file")) {
      o.port_file = need(a);
    } else if (!strcmp(a, "--truth")) {
      o.truth = need(a);
    } else if (!strcmp(a, "--eeprom")) {
      o.eeprom = need(a);
    } else if (!strcmp(a, "--plant")) {
      o.plant_file = need(a);
    } else if (!strcmp(a, "--seed")) {
      if (!parse_long(need(a), &o.seed) || o.seed < 0) die("bad --seed (integer >= 0): ", argv[i]);
    } else if (!strcmp(a, "--ticks")) {
      if (!parse_long(need(a), &o.max_ticks) || o.max_ticks < 0) die("bad --ticks (integer >= 0): ", argv[i]);
    } else if (!strcmp(a, "--watchdog-ms")) {
      if (!parse_long(need(a), &o.watchdog_ms) || o.watchdog_ms < 0) die("bad --watchdog-ms: ", argv[i]);
    } else {
      die("unknown option (try --help): ", a);
    }
  }
  return o;
}

// ---------------------------------------------------------------- pty

int g_master = -1, g_slave = -1;

void open_pty(char* path, size_t n) {
  g_master = posix_openpt(O_RDWR | O_NOCTTY);
  if (g_master < 0 || grantpt(g_master) || unlockpt(g_master)) die("cannot open a pseudo-terminal: ", strerror(errno));
  const char* name = ptsname(g_master);
  if (!name) die("ptsname failed");
  snprintf(path, n, "%s", name);
  // Keep a slave fd open: the master never sees EIO/hang-up while no client is
  // connected, and the line discipline is raw (no echo, no CR/LF mapping) from the start.
  g_slave = open(path, O_RDWR | O_NOCTTY);
  if (g_slave < 0) die("cannot open the pty slave: ", strerror(errno));
  termios t;
  if (tcgetattr(g_slave, &t) == 0) {
    cfmakeraw(&t);
    tcsetattr(g_slave, TCSANOW, &t);
  }
  fcntl(g_master, F_SETFL, fcntl(g_master, F_GETFL) | O_NONBLOCK);
}

// ---------------------------------------------------------------- state

struct Runtime {
  Options opt;
  plant::Plant* plant = nullptr;
  plant::Mpu6050* mpu = nullptr;
  FILE* truth = nullptr;
  double rate_bytes = 100.0;   // UART bytes per tick each way
  double credit_in = 0.0, credit_out = 0.0;
  uint64_t rx_bytes = 0, tx_bytes = 0;
  uint64_t garbled_bytes = 0;  // --strict-baud: bytes mangled while the rates differed
  uint64_t overruns = 0, resyncs = 0;
  int64_t stalled_ns = 0;   // wall time given up by the resyncs (simulated time stood still)
  int64_t start_ns = 0;
  uint32_t watchdog_resets = 0;
};
Runtime R;

// Real time: how far behind the wall clock the simulator catches up tick by tick, ns.
constexpr int64_t kMaxCatchUpNs = 5000000;

// The line between the device's UART and the pty.  The HAL's rings are the AVR's; these
// "wire" buffers only batch the pty system calls (the tty layer costs microseconds per
// call): in lockstep the pty is read at most every kPollTicks idle ticks (and at every
// `step`) and written per 4 KB and at the end of every `step`; in realtime every tick.
constexpr size_t kWireSize = 65536;
constexpr uint32_t kPollTicks = 8;
constexpr size_t kFlushBytes = 4096;
uint8_t g_win[kWireSize];
size_t g_win_len = 0, g_win_pos = 0;
uint32_t g_idle_ticks = kPollTicks;
uint8_t g_wout[kWireSize];
size_t g_wout_len = 0;

void wire_fill(bool force) {
  if (g_win_pos < g_win_len) return;
  g_win_pos = g_win_len = 0;
  if (!force && R.opt.lockstep && ++g_idle_ticks < kPollTicks) return;
  g_idle_ticks = 0;
  const ssize_t got = read(g_master, g_win, sizeof g_win);
  if (got > 0) g_win_len = (size_t)got;
}

uint32_t g_flush_wait = 0;  // ticks to wait after a flush that found the pty full

void wire_flush() {
  size_t done = 0;
  while (done < g_wout_len) {
    const ssize_t put = write(g_master, g_wout + done, g_wout_len - done);
    if (put <= 0) break;  // nobody reading and the pty queue is full: keep the rest
    done += (size_t)put;
  }
  if (done) {
    memmove(g_wout, g_wout + done, g_wout_len - done);
    g_wout_len -= done;
  }
}

// --strict-baud: the host's pty rate differs from the UART's, so every byte is garbage
// (a receiver sampling at the wrong rate sees other bits and framing errors).
bool g_garble = false;
uint8_t garble(uint8_t b) {
  ++R.garbled_bytes;
  return (uint8_t)((b ^ 0xA5) | 0x01);  // never the 0x00 delimiter: whole frames turn bad
}
void update_garble() {
  if (!R.opt.strict_baud) return;
  const long host = pty_speed_baud(g_slave);
  const long fw = R.opt.baud ? R.opt.baud : (long)simhal::sim().baud;
  g_garble = host != fw;
}

void uart_in() {
  simhal::Sim& s = simhal::sim();
  R.credit_in += R.rate_bytes;
  const int n = (int)R.credit_in;
  wire_fill(false);
  int k = 0;
  while (k < n && g_win_pos < g_win_len) {
    uint8_t b = g_win[g_win_pos++];
    if (g_garble) b = garble(b);
    ++k;
    if (s.loopback) {
      if (!s.tx.push(b)) ++s.rx_dropped;
    } else if (!s.rx.push(b)) {
      ++s.rx_dropped;  // UART overrun: the AVR loses the byte too
    }
  }
  R.rx_bytes += (uint64_t)k;
  R.credit_in -= k;
  if (k < n) R.credit_in = fmod(R.credit_in, 1.0);  // idle line: no banking
}

// Moves up to *budget bytes from the TX ring onto the wire.  When the wire is full
// (the host does not read) the bytes wait in the ring and the core sees no room.
void uart_out(int* budget) {
  simhal::Sim& s = simhal::sim();
  simhal::Ring& t = s.tx;
  int moved = 0;
  while (moved < *budget && t.tail != t.head && g_wout_len < kWireSize) {
    g_wout[g_wout_len++] = g_garble ? garble(t.buf[t.tail]) : t.buf[t.tail];
    t.tail = (uint16_t)(t.tail + 1 == t.size ? 0 : t.tail + 1);
    ++moved;
  }
  *budget -= moved;
  R.tx_bytes += (uint64_t)moved;
  if (!R.opt.lockstep) {
    wire_flush();
  } else if (g_wout_len >= kFlushBytes) {
    if (g_flush_wait) {
      --g_flush_wait;  // the pty was full: do not retry the system call every tick
    } else {
      const size_t before = g_wout_len;
      wire_flush();
      if (g_wout_len == before) g_flush_wait = kPollTicks;
    }
  }
}

void write_truth_header() {
  fputs("tick,t_s,theta1_deg,theta2_deg,omega1_deg_s,omega2_deg_s,x_mm,z_mm,bar_deg,bar_rate_deg_s,"
        "ax_m_s2,az_m_s2,i1_A,i2_A,tau1_Nm,tau2_Nm,duty1,duty2,enc1,enc2,enabled,at_stop,"
        "sense1_V,sense2_V,adc1,adc2,winding1_C,winding2_C,finger_fx_N,finger_fz_N\n",
        R.truth);
}

void write_truth() {
  const plant::State& st = R.plant->state();
  const simhal::Sim& s = simhal::sim();
  // The power stage's truth last (columns are also read by position): the sense voltage at
  // the pin and its ADC counts without noise, and the winding temperatures; then the finger
  // load on C (the force the finger exerts on the mechanism, x and z).
  fprintf(R.truth, "%u,%.6f,%.6f,%.6f,%.5f,%.5f,%.5f,%.5f,%.4f,%.4f,%.5f,%.5f,%.5f,%.5f,%.6f,%.6f,%d,%d,%d,%d,%d,%d,"
          "%.5f,%.5f,%d,%d,%.4f,%.4f,%.6f,%.6f\n",
          s.tick, st.t_s, st.theta_rad[0] / kDeg, st.theta_rad[1] / kDeg, st.omega_rad_s[0] / kDeg,
          st.omega_rad_s[1] / kDeg, st.x_mm, st.z_mm, st.bar_rad / kDeg, st.bar_rate_rad_s / kDeg,
          st.ax_m_s2, st.az_m_s2, st.current_A[0], st.current_A[1], st.motor_torque_Nm[0],
          st.motor_torque_Nm[1], s.duty[0], s.duty[1], (int)s.enc_latched[0], (int)s.enc_latched[1],
          s.enabled ? 1 : 0, st.at_stop ? 1 : 0, st.sense_V[0], st.sense_V[1], R.plant->adc_counts_clean(0),
          R.plant->adc_counts_clean(1), st.winding_C[0], st.winding_C[1], st.finger_force_N[0],
          st.finger_force_N[1]);
}

void save_eeprom() {
  simhal::Sim& s = simhal::sim();
  if (!R.opt.eeprom || !s.nv_dirty) return;
  char tmp[4096];
  snprintf(tmp, sizeof tmp, "%s.tmp", R.opt.eeprom);
  FILE* f = fopen(tmp, "wb");
  if (!f) {
    fprintf(stderr, "fivebar-sim: cannot write %s: %s\n", tmp, strerror(errno));
    return;
  }
  const size_t n = fwrite(s.nv, 1, sizeof s.nv, f);
  fclose(f);
  if (n == sizeof s.nv && rename(tmp, R.opt.eeprom) == 0) s.nv_dirty = false;  // atomic replace
}

void load_eeprom() {
  if (!R.opt.eeprom) return;
  FILE* f = fopen(R.opt.eeprom, "rb");
  if (!f) return;  // first run: erased EEPROM
  uint8_t buf[simhal::kNvSize];
  const size_t n = fread(buf, 1, sizeof buf, f);
  fclose(f);
  if (n != sizeof buf) die("EEPROM file has the wrong size (want 1024 bytes): ", R.opt.eeprom);
  memcpy(simhal::sim().nv, buf, sizeof buf);
}

void run_tick() {
  simhal::Sim& s = simhal::sim();
  // (1) physics over the last millisecond with the PWM the firmware set.
  R.plant->step(1e-3);
  // (2) encoders latched, the I2C transfer completes.
  simhal::begin_tick();
  // (3) bytes that arrived on the line during the millisecond, at the firmware's rate
  // (or the forced --baud).
  if (!R.opt.baud) R.rate_bytes = (double)s.baud / 10.0 / 1000.0;
  update_garble();
  uart_in();
  // (4) the core.
  fivebar::fw_tick();
  R.credit_out += R.rate_bytes;
  int budget = (int)R.credit_out;
  for (int i = 0; i < 3; ++i) {
    fivebar::fw_poll();
    uart_out(&budget);
  }
  const int sent = (int)R.credit_out - budget;
  R.credit_out -= sent;
  if (budget > 0) R.credit_out = fmod(R.credit_out, 1.0);  // idle line: no banking
  if (R.truth) write_truth();
  ++s.tick;
  if (R.opt.watchdog_ms > 0 && s.tick - s.last_kick_tick > (uint32_t)R.opt.watchdog_ms) {
    simhal::power_cycle();
    s.reset_cause = 4;  // ResetCause WATCHDOG
    s.last_kick_tick = s.tick;
    ++R.watchdog_resets;
    fivebar::fw_init();
  }
  if ((s.tick % 1000) == 0) save_eeprom();
}

void print_state() {
  const plant::State& st = R.plant->state();
  const simhal::Sim& s = simhal::sim();
  printf("state tick=%u theta1_deg=%.6f theta2_deg=%.6f omega1_deg_s=%.5f omega2_deg_s=%.5f x_mm=%.5f z_mm=%.5f "
         "bar_deg=%.4f i1_A=%.5f i2_A=%.5f duty1=%d duty2=%d enc1=%d enc2=%d enabled=%d estop=%d at_stop=%d\n",
         s.tick, st.theta_rad[0] / kDeg, st.theta_rad[1] / kDeg, st.omega_rad_s[0] / kDeg,
         st.omega_rad_s[1] / kDeg, st.x_mm, st.z_mm, st.bar_rad / kDeg, st.current_A[0], st.current_A[1],
         s.duty[0], s.duty[1], (int)s.enc_latched[0], (int)s.enc_latched[1], s.enabled ? 1 : 0,
         s.estop ? 1 : 0, st.at_stop ? 1 : 0);
}

void print_stats() {
  const simhal::Sim& s = simhal::sim();
  const double wall_s = (double)(simhal::host_ns() - R.start_ns) * 1e-9;
  printf("stats tick=%u wall_s=%.6f rx_bytes=%llu tx_bytes=%llu rx_dropped=%u tx_refused=%u overruns=%llu "
         "resyncs=%llu i2c_transactions=%u i2c_nacks=%u nv_writes=%u watchdog_kicks=%u watchdog_resets=%u "
         "i2c_hung_ticks=%u i2c_recoveries=%u enc_noise0=%u enc_noise1=%u enc_errors0=%u enc_errors1=%u "
         "baud=%u garbled_bytes=%llu stalled_s=%.6f\n",
         s.tick, wall_s, (unsigned long long)R.rx_bytes, (unsigned long long)R.tx_bytes, s.rx_dropped,
         s.tx_refused, (unsigned long long)R.overruns, (unsigned long long)R.resyncs, s.i2c_transactions,
         s.i2c_nacks, s.nv_writes, s.watchdog_kicks, R.watchdog_resets, s.i2c_hung_ticks, s.i2c_recoveries,
         s.enc_noise_events[0], s.enc_noise_events[1], (unsigned)s.enc_errors[0], (unsigned)s.enc_errors[1],
         (unsigned)(R.opt.baud ? R.opt.baud : (long)s.baud), (unsigned long long)R.garbled_bytes,
         (double)R.stalled_ns * 1e-9);
}

// One stdin command; returns false on quit.
bool handle_command(char* line) {
  simhal::Sim& s = simhal::sim();
  char cmd[32] = {0}, a1[64] = {0}, a2[64] = {0}, a3[64] = {0};
  const int n = sscanf(line, "%31s %63s %63s %63s", cmd, a1, a2, a3);
  if (n <= 0) return true;
  if (!strcmp(cmd, "quit") || !strcmp(cmd, "exit")) return false;
  if (!strcmp(cmd, "step")) {
    long k;
    if (!R.opt.lockstep) printf("err step needs --lockstep\n");
    else if (n < 2 || !parse_long(a1, &k) || k < 0) printf("err usage: step N (N >= 0)\n");
    else {
      wire_fill(true);  // bytes the host wrote before this step
      for (long i = 0; i < k && !g_stop; ++i) run_tick();
      wire_flush();     // everything sent until now is readable when the host sees "ok"
      printf("ok %u\n", s.tick);
    }
  } else if (!strcmp(cmd, "set")) {
    char* end = nullptr;
    const double v = n >= 3 ? strtod(a2, &end) : 0.0;
    if (n < 3 || end == a2 || *end) printf("err usage: set NAME VALUE\n");
    else if (!R.plant->set_param(a1, v)) printf("err unknown parameter %s\n", a1);
    else printf("ok\n");
  } else if (!strcmp(cmd, "get")) {
    double v;
    if (n < 2 || !R.plant->params().get(a1, &v)) printf("err unknown parameter %s\n", n < 2 ? "" : a1);
    else printf("value %s %.12g\n", a1, v);
  } else if (!strcmp(cmd, "pose")) {
    char* e1 = nullptr;
    char* e2 = nullptr;
    const double t1 = n >= 3 ? strtod(a1, &e1) : 0.0, t2 = n >= 3 ? strtod(a2, &e2) : 0.0;
    if (n < 3 || *e1 || *e2) printf("err usage: pose THETA1_DEG THETA2_DEG\n");
    else {
      plant::Kin k;
      if (!plant::kinematics(R.plant->derived(), R.plant->params().singular_margin_mm * 1e-3, t1 * kDeg,
                             t2 * kDeg, &k)) {
        printf("err pose cannot be assembled\n");
      } else {
        R.plant->reset(t1 * kDeg, t2 * kDeg);  // placed by hand: the counters read 0 here
        s.enc_offset[0] = s.enc_offset[1] = 0;
        printf("ok\n");
      }
    }
  } else if (!strcmp(cmd, "inject")) {
    long v1 = 1, v2 = 1;
    const bool h1 = n >= 3 && parse_long(a2, &v1);
    const bool h2 = n >= 4 && parse_long(a3, &v2);
    (void)h2;
    if (!strcmp(a1, "estop")) {
      // the button: contact B opens and contact A cuts the motor supply (released: both close)
      s.estop = !h1 || v1 != 0;
      R.plant->set_supply(!s.estop);
      printf("ok\n");
    } else if (!strcmp(a1, "estop_contact")) {
      // contact B alone (contact A and the supply untouched): a welded relay or a bypassed
      // contact A when opened with the supply on, a dropped relay when the supply is cut
      s.estop = !h1 || v1 != 0;
      printf("ok\n");
    } else if (!strcmp(a1, "imu_absent")) {
      s.imu_absent = !h1 || v1 != 0;
      printf("ok\n");
    } else if (!strcmp(a1, "imu_stuck")) {
      R.mpu->set_stuck(!h1 || v1 != 0);
      printf("ok\n");
    } else if (!strcmp(a1, "i2c_stuck")) {
      s.i2c_stuck = (!h1 || v1 != 0) && strcmp(a2, "off") != 0;  // 1/on (default) or 0/off
      printf("ok\n");
    } else if (!strcmp(a1, "encoder_noise")) {
      // inject encoder_noise J RATE_PER_S (0 = off)
      char* end = nullptr;
      const double rate = n >= 4 ? strtod(a3, &end) : -1.0;
      if (!h1 || v1 < 0 || v1 > 1 || n < 4 || *end || !(rate >= 0.0) || rate > 1e6) {
        printf("err usage: inject encoder_noise J RATE_PER_S (J = 0 or 1, 0 <= RATE <= 1e6)\n");
      } else {
        s.enc_noise_rate[v1] = rate;
        s.enc_noise_acc[v1] = 0.0;
        printf("ok\n");
      }
    } else if (!strcmp(a1, "encoder_cut") || !strcmp(a1, "stall")) {
      // inject encoder_cut J [0|1], inject stall J [0|1]
      if (!h1 || v1 < 0 || v1 > 1) {
        printf("err usage: inject %s J [0|1] (J = 0 or 1)\n", a1);
      } else {
        const bool on = n < 4 || v2 != 0;
        if (!strcmp(a1, "stall")) R.plant->set_joint_locked((int)v1, on);
        else s.enc_cut[v1] = on;
        printf("ok\n");
      }
    } else if (!strcmp(a1, "power_cycle")) {
      simhal::power_cycle();
      fivebar::fw_init();
      printf("ok\n");
    } else {
      printf("err unknown injection %s (estop, estop_contact, imu_absent, imu_stuck, i2c_stuck, encoder_cut, encoder_noise, stall, power_cycle)\n", a1);
    }
  } else if (!strcmp(cmd, "nv")) {
    // nv ADDR [VALUE]: peek or poke the simulated EEPROM (tests, inspection).
    long addr, val;
    if (n < 2 || !parse_long(a1, &addr) || addr < 0 || addr >= (long)simhal::kNvSize) {
      printf("err usage: nv ADDR [VALUE] (0 <= ADDR < %u)\n", (unsigned)simhal::kNvSize);
    } else if (n >= 3) {
      if (!parse_long(a2, &val) || val < 0 || val > 255) printf("err VALUE must be 0..255\n");
      else {
        s.nv[addr] = (uint8_t)val;
        s.nv_dirty = true;
        printf("ok\n");
      }
    } else {
      printf("nv %ld %u\n", addr, (unsigned)s.nv[addr]);
    }
  } else if (!strcmp(cmd, "state")) {
    print_state();
  } else if (!strcmp(cmd, "stats")) {
    print_stats();
  } else {
    printf("err unknown command %s\n", cmd);
  }
  fflush(stdout);
  return true;
}

// Realtime mode: gather stdin bytes without blocking; run complete lines.
bool poll_stdin() {
  static char buf[4096];
  static size_t len = 0;
  pollfd p = {0, POLLIN, 0};
  while (poll(&p, 1, 0) > 0 && (p.revents & (POLLIN | POLLHUP))) {
    const ssize_t got = read(0, buf + len, sizeof(buf) - 1 - len);
    if (got <= 0) return true;  // stdin closed: keep running (realtime runs until a signal/--ticks)
    len += (size_t)got;
    buf[len] = 0;
    char* nl;
    while ((nl = strchr(buf, '\n')) != nullptr) {
      *nl = 0;
      const bool go = handle_command(buf);
      const size_t used = (size_t)(nl - buf) + 1;
      memmove(buf, nl + 1, len - used + 1);
      len -= used;
      if (!go) return false;
    }
    if (len >= sizeof(buf) - 1) len = 0;  // an absurd line: drop it
  }
  return true;
}

}  // namespace

int main(int argc, char** argv) {
  R.opt = parse_args(argc, argv);
  signal(SIGINT, on_signal);
  signal(SIGTERM, on_signal);
  signal(SIGPIPE, SIG_IGN);

  plant::Params params;
  if (R.opt.plant_file) {
    FILE* f = fopen(R.opt.plant_file, "rb");
    if (!f) die("cannot read --plant file: ", R.opt.plant_file);
    static char text[65536];
    const size_t n = fread(text, 1, sizeof(text) - 1, f);
    fclose(f);
    text[n] = 0;
    char err[160];
    if (params.apply_json(text, err, sizeof err) < 0) die(err);
  }
  if (R.opt.seed >= 0) params.seed = (double)R.opt.seed;
  static plant::Plant plant_obj(params);
  static plant::Mpu6050 mpu_obj(&plant_obj);
  R.plant = &plant_obj;
  R.mpu = &mpu_obj;
  plant_obj.reset(kZeroTheta1Deg * kDeg, kZeroTheta2Deg * kDeg);
  simhal::init(&plant_obj, &mpu_obj);
  simhal::sim().loopback = R.opt.loopback;
  // 8N1: 10 bits per byte
  R.rate_bytes = (double)(R.opt.baud ? R.opt.baud : (long)simhal::sim().baud) / 10.0 / 1000.0;
  load_eeprom();
  if (R.opt.truth) {
    R.truth = fopen(R.opt.truth, "w");
    if (!R.truth) die("cannot write --truth file: ", R.opt.truth);
    static char tbuf[1 << 16];
    setvbuf(R.truth, tbuf, _IOFBF, sizeof tbuf);
    write_truth_header();
  }

  char path[256];
  open_pty(path, sizeof path);
  if (R.opt.port_file) {
    FILE* f = fopen(R.opt.port_file, "w");
    if (!f) die("cannot write --port-file: ", R.opt.port_file);
    fprintf(f, "%s\n", path);
    fclose(f);
  }
  printf("PORT %s\n", path);
  fflush(stdout);

  fivebar::fw_init();
  R.start_ns = simhal::host_ns();

  if (R.opt.lockstep) {
    char line[4096];
    while (!g_stop && fgets(line, sizeof line, stdin)) {
      if (!handle_command(line)) break;
    }
  } else {
    timespec next;
    clock_gettime(CLOCK_MONOTONIC, &next);
    while (!g_stop) {
      if (R.opt.max_ticks >= 0 && (long)simhal::sim().tick >= R.opt.max_ticks) break;
      // Absolute deadlines: drift-free 1 kHz.
      next.tv_nsec += 1000000;
      if (next.tv_nsec >= 1000000000) {
        next.tv_nsec -= 1000000000;
        ++next.tv_sec;
      }
      clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &next, nullptr);
      const int64_t late = simhal::host_ns() - ((int64_t)next.tv_sec * 1000000000LL + next.tv_nsec);
      if (late > 1000000) ++R.overruns;  // started more than one tick late
      // More than kMaxCatchUpNs behind (the host did not schedule us): resync instead of running
      // the missed ticks in a burst.  A burst would read every byte that arrived meanwhile in
      // its first tick and then count the whole stall against the heartbeat watchdog, so a
      // stalled simulator would fault a host whose Heartbeats were on time; a device never
      // stalls, so simulated time stands still instead.
      if (late > kMaxCatchUpNs) {
        clock_gettime(CLOCK_MONOTONIC, &next);
        ++R.resyncs;
        R.stalled_ns += late;
      }
      run_tick();
      if (!poll_stdin()) break;
    }
  }
  save_eeprom();
  if (R.truth) fclose(R.truth);
  const simhal::Sim& s = simhal::sim();
  fprintf(stderr, "fivebar-sim: %u ticks, rx %llu B, tx %llu B, rx_dropped %u, overruns %llu\n", s.tick,
          (unsigned long long)R.rx_bytes, (unsigned long long)R.tx_bytes, s.rx_dropped,
          (unsigned long long)R.overruns);
  return 0;
}
