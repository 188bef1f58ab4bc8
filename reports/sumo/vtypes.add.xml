<?xml version="1.0" encoding="UTF-8"?>
<additional>
    <!--
    MetaFollower vType for population model: population model (driver not adapted), model lstm_idm-20261214063928-1632189d.
    IDM fitted by least squares to the profile's manoeuvres (plain IDM stepped as SUMO
    does: one evaluation per step, ballistic position update); fit error:
      RMS spacing 8.416 m, RMS speed 0.473 m/s over all;
      constant_5: spacing 0.468 m, speed 0.043 m/s
      constant_10: spacing 4.147 m, speed 0.103 m/s
      constant_20: spacing 3.251 m, speed 0.186 m/s
      constant_30: spacing 19.941 m, speed 1.070 m/s
      stop: spacing 1.101 m, speed 0.321 m/s
      brake_2: spacing 0.887 m, speed 0.286 m/s
      brake_4: spacing 0.690 m, speed 0.315 m/s
      brake_6: spacing 0.557 m, speed 0.316 m/s
      step: spacing 2.174 m, speed 0.129 m/s
      settled gap at 5 m/s: profile 11.81 m, IDM 11.34 m (-4.0 %)
      settled gap at 10 m/s: profile 17.27 m, IDM 12.68 m (-26.6 %)
      settled gap at 20 m/s: profile 15.61 m, IDM 15.88 m (+1.7 %)
    Settled gaps weighted 20 per unit relative error, the one at 20 m/s 3 times more; the standstill gap as a settled one.
    Run SUMO at the same step length with the option step-method.ballistic on.
    -->
    <vType id="population" carFollowModel="IDM" accel="0.2759" decel="1.0386" emergencyDecel="9.0000" tau="0.2681" minGap="10.0000" maxSpeed="27.3199" delta="10.0000" stepping="0.1" speedFactor="1" speedDev="0" length="4.5"/>
    <!--
    MetaFollower vType for AUDI_A4@human: personalised, model lstm_idm-20261214063928-1632189d.
    IDM fitted by least squares to the profile's manoeuvres (plain IDM stepped as SUMO
    does: one evaluation per step, ballistic position update); fit error:
      RMS spacing 9.404 m, RMS speed 0.523 m/s over all;
      constant_5: spacing 0.661 m, speed 0.042 m/s
      constant_10: spacing 4.700 m, speed 0.116 m/s
      constant_20: spacing 2.892 m, speed 0.181 m/s
      constant_30: spacing 22.384 m, speed 1.200 m/s
      stop: spacing 1.209 m, speed 0.342 m/s
      brake_2: spacing 0.873 m, speed 0.285 m/s
      brake_4: spacing 0.679 m, speed 0.313 m/s
      brake_6: spacing 0.550 m, speed 0.315 m/s
      step: spacing 2.304 m, speed 0.130 m/s
      settled gap at 5 m/s: profile 12.07 m, IDM 11.24 m (-6.9 %)
      settled gap at 10 m/s: profile 17.76 m, IDM 12.48 m (-29.7 %)
      settled gap at 20 m/s: profile 15.21 m, IDM 15.50 m (+1.9 %)
    Settled gaps weighted 20 per unit relative error, the one at 20 m/s 3 times more; the standstill gap as a settled one.
    Run SUMO at the same step length with the option step-method.ballistic on.
    -->
    <vType id="AUDI_A4@human" carFollowModel="IDM" accel="0.2936" decel="1.0733" emergencyDecel="9.0000" tau="0.2479" minGap="10.0000" maxSpeed="26.9617" delta="10.0000" stepping="0.1" speedFactor="1" speedDev="0" length="4.5"/>
    <!--
    MetaFollower vType for MERCEDES_GLE450@human: personalised, model lstm_idm-20261214063928-1632189d.
    IDM fitted by least squares to the profile's manoeuvres (plain IDM stepped as SUMO
    does: one evaluation per step, ballistic position update); fit error:
      RMS spacing 7.558 m, RMS speed 0.442 m/s over all;
      constant_5: spacing 0.419 m, speed 0.038 m/s
      constant_10: spacing 0.081 m, speed 0.005 m/s
      constant_20: spacing 0.098 m, speed 0.011 m/s
      constant_30: spacing 18.584 m, speed 1.059 m/s
      stop: spacing 0.374 m, speed 0.132 m/s
      brake_2: spacing 0.561 m, speed 0.229 m/s
      brake_4: spacing 0.404 m, speed 0.220 m/s
      brake_6: spacing 0.334 m, speed 0.208 m/s
      step: spacing 0.454 m, speed 0.047 m/s
      settled gap at 5 m/s: profile 11.76 m, IDM 11.75 m (-0.1 %)
      settled gap at 10 m/s: profile 17.27 m, IDM 17.28 m (+0.0 %)
      settled gap at 20 m/s: profile 30.81 m, IDM 30.80 m (-0.0 %)
    Settled gaps weighted 20 per unit relative error, the one at 20 m/s 3 times more; the standstill gap as a settled one.
    Run SUMO at the same step length with the option step-method.ballistic on.
    -->
    <vType id="MERCEDES_GLE450@human" carFollowModel="IDM" accel="0.3012" decel="0.5591" emergencyDecel="9.0000" tau="1.1010" minGap="6.2471" maxSpeed="27.0558" delta="6.1717" stepping="0.1" speedFactor="1" speedDev="0" length="4.5"/>
    <!--
    MetaFollower vType for TESLA_MODELS@human: personalised, model lstm_idm-20261214063928-1632189d.
    IDM fitted by least squares to the profile's manoeuvres (plain IDM stepped as SUMO
    does: one evaluation per step, ballistic position update); fit error:
      RMS spacing 7.776 m, RMS speed 0.442 m/s over all;
      constant_5: spacing 0.457 m, speed 0.036 m/s
      constant_10: spacing 0.296 m, speed 0.007 m/s
      constant_20: spacing 3.848 m, speed 0.148 m/s
      constant_30: spacing 18.719 m, speed 1.047 m/s
      stop: spacing 0.411 m, speed 0.140 m/s
      brake_2: spacing 0.441 m, speed 0.225 m/s
      brake_4: spacing 0.328 m, speed 0.218 m/s
      brake_6: spacing 0.286 m, speed 0.209 m/s
      step: spacing 1.054 m, speed 0.062 m/s
      settled gap at 5 m/s: profile 11.70 m, IDM 11.79 m (+0.8 %)
      settled gap at 10 m/s: profile 17.09 m, IDM 16.72 m (-2.1 %)
    Settled gaps weighted 20 per unit relative error, the one at 20 m/s 3 times more; the standstill gap as a settled one.
    Run SUMO at the same step length with the option step-method.ballistic on.
    -->
    <vType id="TESLA_MODELS@human" carFollowModel="IDM" accel="0.2554" decel="0.5317" emergencyDecel="9.0000" tau="0.9857" minGap="6.8649" maxSpeed="27.2154" delta="10.0000" stepping="0.1" speedFactor="1" speedDev="0" length="4.5"/>
    <!--
    MetaFollower vType for TESLA_MODEL3@ACC-L: personalised, model lstm_idm-20261214063928-1632189d.
    IDM fitted by least squares to the profile's manoeuvres (plain IDM stepped as SUMO
    does: one evaluation per step, ballistic position update); fit error:
      RMS spacing 7.692 m, RMS speed 0.446 m/s over all;
      constant_5: spacing 0.540 m, speed 0.046 m/s
      constant_10: spacing 0.216 m, speed 0.014 m/s
      constant_20: spacing 2.011 m, speed 0.132 m/s
      constant_30: spacing 18.797 m, speed 1.055 m/s
      stop: spacing 0.439 m, speed 0.144 m/s
      brake_2: spacing 0.610 m, speed 0.246 m/s
      brake_4: spacing 0.443 m, speed 0.237 m/s
      brake_6: spacing 0.370 m, speed 0.224 m/s
      step: spacing 0.800 m, speed 0.059 m/s
      settled gap at 5 m/s: profile 12.36 m, IDM 12.39 m (+0.3 %)
      settled gap at 10 m/s: profile 18.41 m, IDM 18.22 m (-1.0 %)
    Settled gaps weighted 20 per unit relative error, the one at 20 m/s 3 times more; the standstill gap as a settled one.
    Run SUMO at the same step length with the option step-method.ballistic on.
    -->
    <vType id="TESLA_MODEL3@ACC-L" carFollowModel="IDM" accel="0.2802" decel="0.5315" emergencyDecel="9.0000" tau="1.1661" minGap="6.5617" maxSpeed="27.1839" delta="10.0000" stepping="0.1" speedFactor="1" speedDev="0" length="4.5"/>
    <!--
    MetaFollower vType for JAGUAR_I_PACE@ACC-L: personalised, model lstm_idm-20261214063928-1632189d.
    IDM fitted by least squares to the profile's manoeuvres (plain IDM stepped as SUMO
    does: one evaluation per step, ballistic position update); fit error:
      RMS spacing 8.264 m, RMS speed 0.448 m/s over all;
      constant_5: spacing 0.676 m, speed 0.045 m/s
      constant_10: spacing 0.863 m, speed 0.016 m/s
      constant_20: spacing 6.791 m, speed 0.161 m/s
      constant_30: spacing 19.089 m, speed 1.057 m/s
      stop: spacing 0.566 m, speed 0.180 m/s
      brake_2: spacing 0.433 m, speed 0.229 m/s
      brake_4: spacing 0.332 m, speed 0.213 m/s
      brake_6: spacing 0.334 m, speed 0.207 m/s
      step: spacing 1.892 m, speed 0.097 m/s
      settled gap at 5 m/s: profile 12.18 m, IDM 12.46 m (+2.3 %)
      settled gap at 10 m/s: profile 18.01 m, IDM 16.86 m (-6.4 %)
    Settled gaps weighted 20 per unit relative error, the one at 20 m/s 3 times more; the standstill gap as a settled one.
    Run SUMO at the same step length with the option step-method.ballistic on.
    -->
    <vType id="JAGUAR_I_PACE@ACC-L" carFollowModel="IDM" accel="0.2126" decel="0.5659" emergencyDecel="9.0000" tau="0.8786" minGap="8.0701" maxSpeed="27.2457" delta="10.0000" stepping="0.1" speedFactor="1" speedDev="0" length="4.5"/>
</additional>
