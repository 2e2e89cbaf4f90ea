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
