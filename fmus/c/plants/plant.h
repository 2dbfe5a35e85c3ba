/* The gimbal plants of models/ (the Python reference implementation) in C99: the
 * linear (3.23)/(3.33), simplified (3.20)-(3.22)/(3.30)-(3.32) and non-linear
 * (3.1)-(3.19)/(3.24)-(3.29) models of the inner and outer gimbal.
 *
 * The parameters come from the parameter files through fmus/c_plant_params.py, which
 * generates plant_params_data.h (the thesis values of each axis, with their TOML keys)
 * and plant_params_set(), which sets a parameter by its TOML key.
 *
 * No allocation: a Plant is a plain struct; the caller owns its memory.
 */
#ifndef GIMBAL_PLANT_H
#define GIMBAL_PLANT_H

#include <stddef.h>

#define PLANT_MAX_STATES 4
#define PLANT_MAX_POLY 8        /* polynomial coefficients */
#define PLANT_MAX_EDGES 16      /* band edges of (3.18) and (3.29) */
#define PLANT_MAX_PENDING 1024  /* delayed commands of the input_delay effect */

enum { PLANT_LINEAR = 0, PLANT_SIMPLIFIED = 1, PLANT_NONLINEAR = 2 };
enum { PLANT_AXIS_INNER = 0, PLANT_AXIS_OUTER = 1 };
/* the load_torque metadata of a parameter file (models/nonlinear.py LOAD_TORQUE_MODELS) */
enum { PLANT_LOAD_THESIS = 0, PLANT_LOAD_COULOMB = 1 };

/* A fitted polynomial held at the edge of its domain (models/functions.py). */
typedef struct {
    int n;                          /* number of coefficients, highest power first */
    double c[PLANT_MAX_POLY];
    double low, high;               /* the domain */
} PlantPoly;

/* Bit per effect of models/effects.py switched on. */
enum {
    PLANT_EFFECT_HARNESS_SPRING = 1, PLANT_EFFECT_TORQUE_BIAS = 2,
    PLANT_EFFECT_STRIBECK_FRICTION = 4, PLANT_EFFECT_INPUT_DELAY = 8,
    PLANT_EFFECT_CURRENT_OFFSET = 16, PLANT_EFFECT_COGGING = 32, PLANT_EFFECT_VIBRATION = 64
};

/* Every parameter any plant reads; field comments give the parameter-file key. */
typedef struct {
    int axis;                       /* PLANT_AXIS_*: the file's axis metadata */
    int load_model;                 /* PLANT_LOAD_*: the file's load_torque metadata */
    double max_step;                /* largest internal step (s), the FMU's max_step */
    double voltage_limit;           /* drive.voltage_limit */
    double filter_hz;               /* input.filter_hz */
    double dead_zone;               /* input.dead_zone */
    double lower, upper;            /* travel.lower, travel.upper */
    double R, L, K, J, B;           /* motor.* */
    double stop_stiffness;          /* limit_stop.stiffness */
    double stop_damping;            /* limit_stop.damping */
    /* inner load torque (3.16)-(3.19) */
    double t0_positive, t0_negative;          /* nonlinear.t0.positive/negative_voltage */
    int n_t0_edges;
    double t0_edges[PLANT_MAX_EDGES];         /* nonlinear.t0.zero_voltage_rate_edges */
    int n_t0_values;
    double t0_values[PLANT_MAX_EDGES + 1];    /* nonlinear.t0.zero_voltage_values */
    PlantPoly t1_positive, t1_negative;       /* nonlinear.t1.positive/negative */
    /* outer load torque (3.27)-(3.29) */
    double rate_threshold;                    /* nonlinear.rate_threshold */
    double hold_torque;                       /* nonlinear.hold_torque */
    double outer_t1, outer_t3, outer_t7;      /* nonlinear.t1, nonlinear.t3, nonlinear.t7 */
    double rising_rate;                       /* nonlinear.schedule.rising_voltage_rate */
    int n_rising_row;
    double rising_row[4];                     /* nonlinear.schedule.rising_row */
    double falling_rate;                      /* nonlinear.schedule.falling_voltage_rate */
    int n_falling_row;
    double falling_row[4];                    /* nonlinear.schedule.falling_row */
    int n_band_edges;
    double band_edges[PLANT_MAX_EDGES];       /* nonlinear.bands.upper_edges */
    int n_band_rows;                          /* entries (4 per row) */
    double band_rows[4 * (PLANT_MAX_EDGES + 1)]; /* nonlinear.bands.rows */
    /* simplified (3.20)-(3.22)/(3.30)-(3.32) and linear (3.23)/(3.33) models */
    PlantPoly gain_positive, gain_negative;   /* simplified.gain_positive/negative */
    double simplified_lowpass_hz;             /* simplified.lowpass_hz */
    double linear_gain;                       /* linear.gain */
    double linear_lowpass_hz;                 /* linear.lowpass_hz */
    /* calibration base model and effects (models/friction.py, models/effects.py) */
    double coulomb;                           /* friction.coulomb */
    int effects;                              /* PLANT_EFFECT_* bits */
    double spring_stiffness, spring_rest;     /* effects.harness_spring.* */
    double bias_torque;                       /* effects.torque_bias.torque */
    double stribeck_torque, stribeck_velocity; /* effects.stribeck_friction.* */
    double input_delay;                       /* effects.input_delay.delay */
    double current_offset;                    /* effects.current_offset.offset */
    double cogging_amplitude, cogging_cycles, cogging_phase; /* effects.cogging.* */
    double vibration_amplitude, vibration_frequency, vibration_phase; /* effects.vibration.* */
} PlantParams;

/* The eigen-decomposition of one mode's linear part (models/integrator.py LinearPart). */
typedef struct {
    int n;
    double lam[PLANT_MAX_STATES];
    double V[PLANT_MAX_STATES][PLANT_MAX_STATES], W[PLANT_MAX_STATES][PLANT_MAX_STATES];
    double Wb[PLANT_MAX_STATES], Wk[PLANT_MAX_STATES];
} PlantLinearPart;

/* ETD2RK coefficients of one mode for one step length (integrator.py Coefficients). */
typedef struct {
    int mode;
    double tau;
    double P[PLANT_MAX_STATES][PLANT_MAX_STATES];
    double b[PLANT_MAX_STATES], k[PLANT_MAX_STATES], c[PLANT_MAX_STATES];
} PlantCoefficients;

#define PLANT_CACHE 8

typedef struct {
    PlantParams p;
    int kind;
    int n;                          /* states */
    char error[256];
    /* derived */
    double filter_pole, lowpass_pole, hold_damping, max_step;
    int sticks, keeps_clock, load;  /* load: 0 none, 1 inner (3.16), 2 outer (3.27) */
    int slides;                     /* the load torque has rate edges to slide on */
    int forcing_index;
    double input_vector[PLANT_MAX_STATES];
    double rest_edges[2];           /* outer (3.27): rate edges -+threshold with no voltage */
    int n_levels;
    double levels[PLANT_MAX_EDGES + 1];
    PlantLinearPart parts[4];       /* by mode: gate_open + 2 * pinned */
    PlantCoefficients cache[PLANT_CACHE];
    int n_cache, next_cache;
    /* state */
    double x[PLANT_MAX_STATES];
    double u;                       /* commanded voltage of the interval, clamped */
    double load_t[4];               /* outer schedule memory t2, t4, t5, t6 (3.28) */
    int slip;                       /* friction state: 0 stuck, +-1 sliding */
    double stuck_at;
    int edge;                       /* the rate edge slid on (Filippov), or -1 */
    double pin_rate;                /* the pinned rate: 0 stuck, the edge's on an edge */
    int pinned;                     /* stuck, or sliding on a rate edge */
    double clock, delayed;
    int n_pending, pending_head;
    double pending_t[PLANT_MAX_PENDING], pending_u[PLANT_MAX_PENDING];
    /* within a step */
    int gate_open;
    double segment_u_a, time_torque;
    int region;
    int event_is_friction;
} Plant;

/* 0 on success; otherwise nonzero and plant_error() says why. */
int plant_init(Plant *plant, int kind, const PlantParams *params);
int plant_reset(Plant *plant, double position);
int plant_step(Plant *plant, double voltage, double dt);
const char *plant_error(const Plant *plant);
size_t plant_sizeof(void);

double plant_position(const Plant *plant);        /* rad, unquantised */
double plant_rate(const Plant *plant);            /* rad/s */
double plant_current(const Plant *plant);         /* A (with the current_offset effect) */
double plant_applied_voltage(const Plant *plant); /* u_a after filter and dead zone (V) */
double plant_commanded_voltage(const Plant *plant);

/* Flat state, the layout of models.Plant.get_state(). */
int plant_state_size(const Plant *plant);
int plant_get_state(const Plant *plant, double *out, int capacity); /* returns size or -1 */
int plant_set_state(Plant *plant, const double *state, int size);

/* For hosts that call the plants across a language binding (plant_run.c; the ctypes
 * binding models/compiled.py): plant_step, then the outputs position, rate, current and
 * applied voltage into out[0..3]; returns plant_step's code. */
int plant_step_outputs(Plant *plant, double *out, double voltage, double dt);
/* Whole sampled runs: each of n_sets parameter sets on each of n_runs runs (trajectory
 * t = set * n_runs + run), in the Plant `work`. Run r starts at rest at start[r]; the
 * voltage voltage[r * n_samples + k] is held from sample k to k + 1 (dt s). Trajectory t
 * writes PLANT_RUN_OUTPUTS values per sample into out[(t * n_samples + k) * 4 + i]:
 * position, rate, u_f (the input filter's output) and the voltage reaching the filter just
 * before the sample (the command of row k - 1, or of the row the input_delay effect holds
 * then); status[t] is 0, or plant_init's, plant_reset's or plant_step's code (its outputs
 * NaN, the reason in work's plant_error). Returns the number of failed trajectories. */
#define PLANT_RUN_OUTPUTS 4
int plant_run_sets(Plant *work, int kind, const PlantParams *sets, int n_sets, int n_runs,
                   int n_samples, double dt, const double *voltage, const double *start,
                   double *out, int *status);

/* Sensors (models/sensors.py): encoder quantisation, as the plant FMU's encoder_counts. */
double plant_encoder_quantize(double position, int counts_per_rev);

/* Generated (fmus/c_plant_params.py): set a parameter by its parameter-file key; 0 ok,
 * -1 unknown key, -2 wrong number of values. Setting an effect's key switches it on. */
int plant_params_set(PlantParams *params, const char *key, const double *values, int n);
/* Generated: the byte offset in PlantParams of the double a scalar key sets (max_step too),
 * for a host that writes many parameter sets at once; -1 for another key. It does not
 * switch an effect on (plant_params_set of one of its keys does). */
long plant_params_offset(const char *key);
/* PlantParams is plain data: plant_params_sizeof() for a host that allocates it. */
size_t plant_params_sizeof(void);
void plant_params_set_meta(PlantParams *params, int axis, int load_model);
/* The thesis parameters of an axis (PLANT_AXIS_*); NULL for another number. */
const PlantParams *plant_params_thesis(int axis);

#endif
