# Health of the Controller node (published each MPC sample and at least at 10 Hz).
uint8 FALLBACK_NONE=0        # NMPC solution of this sample in use
uint8 FALLBACK_SHIFTED=1     # previous solution shifted by one sample
uint8 FALLBACK_TERMINAL=2    # terminal controllers (47)-(48), (51)-(52)
uint8 FALLBACK_HOLD=3        # no valid state: last safe command held

std_msgs/Header header
FlightMode mode
string solver_status         # solver's own return status text
bool solve_success           # last NMPC solve converged within its time budget
float64 solve_time_s         # wall time of the last NMPC solve [s]
uint32 iterations            # solver iterations of the last solve
uint8 fallback               # FALLBACK_*
string fallback_reason       # why the fallback is in use (empty when FALLBACK_NONE)
uint32 mpc_solves            # solves since start
uint32 mpc_failures          # failed or overrun solves since start
float64 feedback_time_s      # wall time of the last feedback + allocation step [s]
bool allocation_feasible     # the commanded wrench allocated inside U_T
ConstraintMargin[] margins   # current constraint margins
builtin_interfaces/Time nominal_initialised  # when the nominal was last started from the measured load state (Algorithm 1's initialisation: the first plan after start-up or after IDLE); zero before
uint32 nominal_initialisations               # nominals started from the measured state since this process started
# Load-state plausibility check (mavts_controller.state_check): a rejected sample reaches neither the MPC nor the feedback
uint32 state_rejections          # load/state samples rejected since start
uint32 state_rejections_in_row   # consecutive rejections now (0: the last sample was accepted)
string state_rejection_reason    # reason of the last rejection (state_check.REASONS; empty before the first)
# Tube of Prop. 2: tracking error over its radius (> 1: outside) and what is then no longer guaranteed
bool inside_tube                 # every tracking error within its radius
float64 position_tube_ratio      # ||p0 - p_bar|| / position tube radius
float64 attitude_tube_ratio      # ||e_R|| / attitude tube radius
string[] guarantees_lost         # constraints not guaranteed while outside the tube (ControlDiagnostics.guarantees_lost)
uint32 mpc_worker_restarts       # restarts of the NMPC worker process since start
