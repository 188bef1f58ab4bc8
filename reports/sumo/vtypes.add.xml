<?xml version="1.0" encoding="UTF-8"?>
<additional>
    <!--
    MetaFollower vType for population model: population model (driver not adapted), model lstm_idm-20261224182239-65988fe7.
    IDM fitted by least squares to the profile's manoeuvres (plain IDM stepped as SUMO
    does: one evaluation per step, ballistic position update); fit error:
      RMS spacing 1.687 m, RMS speed 0.226 m/s over all;
      constant_5: spacing 0.572 m, speed 0.100 m/s
      constant_10: spacing 0.664 m, speed 0.062 m/s
      constant_20: spacing 0.614 m, speed 0.060 m/s
      constant_30: spacing 1.551 m, speed 0.178 m/s
      stop: spacing 0.138 m, speed 0.069 m/s
      start: spacing 5.631 m, speed 0.645 m/s
      brake_2: spacing 0.946 m, speed 0.332 m/s
      brake_4: spacing 0.619 m, speed 0.298 m/s
      brake_6: spacing 0.485 m, speed 0.251 m/s
      step: spacing 0.571 m, speed 0.074 m/s
      settled gap at 5 m/s: profile 12.14 m, IDM 11.91 m (-1.9 %)
      settled gap at 10 m/s: profile 18.93 m, IDM 19.11 m (+1.0 %)
      settled gap at 20 m/s: profile 35.45 m, IDM 35.45 m (+0.0 %)
    Settled gaps weighted 20 per unit relative error, the one at 20 m/s 3 times more; the standstill gap as a settled one.
    Run SUMO at the same step length with the option step-method.ballistic on.
    -->
    <vType id="population" carFollowModel="IDM" accel="1.6479" decel="1.2549" emergencyDecel="9.0000" tau="1.4344" minGap="4.7347" maxSpeed="30.7201" delta="5.1159" stepping="0.1" speedFactor="1" speedDev="0" length="4.5"/>
    <!--
    MetaFollower vType for AUDI_A4@human: personalised, model lstm_idm-20261224182239-65988fe7.
    IDM fitted by least squares to the profile's manoeuvres (plain IDM stepped as SUMO
    does: one evaluation per step, ballistic position update); fit error:
      RMS spacing 1.983 m, RMS speed 0.276 m/s over all;
      constant_5: spacing 1.418 m, speed 0.243 m/s
      constant_10: spacing 1.807 m, speed 0.193 m/s
      constant_20: spacing 1.792 m, speed 0.192 m/s
      constant_30: spacing 1.914 m, speed 0.231 m/s
      stop: spacing 0.269 m, speed 0.097 m/s
      start: spacing 5.278 m, speed 0.659 m/s
      brake_2: spacing 1.195 m, speed 0.373 m/s
      brake_4: spacing 0.613 m, speed 0.292 m/s
      brake_6: spacing 0.608 m, speed 0.271 m/s
      step: spacing 0.379 m, speed 0.081 m/s
      settled gap at 5 m/s: profile 15.52 m, IDM 15.23 m (-1.8 %)
      settled gap at 10 m/s: profile 23.68 m, IDM 23.61 m (-0.3 %)
      settled gap at 20 m/s: profile 43.92 m, IDM 43.92 m (+0.0 %)
    Settled gaps weighted 20 per unit relative error, the one at 20 m/s 3 times more; the standstill gap as a settled one.
    Run SUMO at the same step length with the option step-method.ballistic on.
    -->
    <vType id="AUDI_A4@human" carFollowModel="IDM" accel="1.6944" decel="1.1807" emergencyDecel="9.0000" tau="1.6536" minGap="6.9582" maxSpeed="30.7966" delta="4.1155" stepping="0.1" speedFactor="1" speedDev="0" length="4.5"/>
    <!--
    MetaFollower vType for MERCEDES_GLE450@human: personalised, model lstm_idm-20261224182239-65988fe7.
    IDM fitted by least squares to the profile's manoeuvres (plain IDM stepped as SUMO
    does: one evaluation per step, ballistic position update); fit error:
      RMS spacing 1.774 m, RMS speed 0.249 m/s over all;
      constant_5: spacing 0.352 m, speed 0.043 m/s
      constant_10: spacing 0.272 m, speed 0.006 m/s
      constant_20: spacing 0.200 m, speed 0.016 m/s
      constant_30: spacing 1.012 m, speed 0.123 m/s
      stop: spacing 0.122 m, speed 0.047 m/s
      start: spacing 6.349 m, speed 0.789 m/s
      brake_2: spacing 0.947 m, speed 0.298 m/s
      brake_4: spacing 0.786 m, speed 0.339 m/s
      brake_6: spacing 0.645 m, speed 0.302 m/s
      step: spacing 0.934 m, speed 0.091 m/s
      settled gap at 5 m/s: profile 10.97 m, IDM 10.60 m (-3.4 %)
      settled gap at 10 m/s: profile 16.81 m, IDM 17.13 m (+1.9 %)
      settled gap at 20 m/s: profile 31.01 m, IDM 31.03 m (+0.1 %)
    Settled gaps weighted 20 per unit relative error, the one at 20 m/s 3 times more; the standstill gap as a settled one.
    Run SUMO at the same step length with the option step-method.ballistic on.
    -->
    <vType id="MERCEDES_GLE450@human" carFollowModel="IDM" accel="1.4469" decel="1.0130" emergencyDecel="9.0000" tau="1.3055" minGap="4.0679" maxSpeed="30.5274" delta="6.8969" stepping="0.1" speedFactor="1" speedDev="0" length="4.5"/>
    <!--
    MetaFollower vType for TESLA_MODELS@human: personalised, model lstm_idm-20261224182239-65988fe7.
    IDM fitted by least squares to the profile's manoeuvres (plain IDM stepped as SUMO
    does: one evaluation per step, ballistic position update); fit error:
      RMS spacing 1.493 m, RMS speed 0.240 m/s over all;
      constant_5: spacing 0.423 m, speed 0.062 m/s
      constant_10: spacing 0.383 m, speed 0.024 m/s
      constant_20: spacing 0.098 m, speed 0.009 m/s
      constant_30: spacing 1.192 m, speed 0.134 m/s
      stop: spacing 0.103 m, speed 0.053 m/s
      start: spacing 5.085 m, speed 0.773 m/s
      brake_2: spacing 1.156 m, speed 0.326 m/s
      brake_4: spacing 0.517 m, speed 0.250 m/s
      brake_6: spacing 0.361 m, speed 0.225 m/s
      step: spacing 1.012 m, speed 0.093 m/s
      settled gap at 5 m/s: profile 11.35 m, IDM 10.95 m (-3.5 %)
      settled gap at 10 m/s: profile 17.51 m, IDM 17.81 m (+1.7 %)
      settled gap at 20 m/s: profile 32.46 m, IDM 32.48 m (+0.0 %)
    Settled gaps weighted 20 per unit relative error, the one at 20 m/s 3 times more; the standstill gap as a settled one.
    Run SUMO at the same step length with the option step-method.ballistic on.
    -->
    <vType id="TESLA_MODELS@human" carFollowModel="IDM" accel="1.4835" decel="1.4134" emergencyDecel="9.0000" tau="1.3699" minGap="4.1016" maxSpeed="30.5644" delta="6.6568" stepping="0.1" speedFactor="1" speedDev="0" length="4.5"/>
    <!--
    MetaFollower vType for BMW_I3@ACC-S: personalised, model lstm_idm-20261224182239-65988fe7.
    IDM fitted by least squares to the profile's manoeuvres (plain IDM stepped as SUMO
    does: one evaluation per step, ballistic position update); fit error:
      RMS spacing 1.090 m, RMS speed 0.163 m/s over all;
      constant_5: spacing 0.482 m, speed 0.082 m/s
      constant_10: spacing 0.334 m, speed 0.009 m/s
      constant_20: spacing 0.455 m, speed 0.049 m/s
      constant_30: spacing 0.903 m, speed 0.100 m/s
      stop: spacing 0.122 m, speed 0.057 m/s
      start: spacing 3.557 m, speed 0.440 m/s
      brake_2: spacing 0.652 m, speed 0.242 m/s
      brake_4: spacing 0.609 m, speed 0.273 m/s
      brake_6: spacing 0.522 m, speed 0.218 m/s
      step: spacing 0.807 m, speed 0.058 m/s
      settled gap at 5 m/s: profile 11.65 m, IDM 11.23 m (-3.6 %)
      settled gap at 10 m/s: profile 16.82 m, IDM 17.20 m (+2.2 %)
      settled gap at 20 m/s: profile 29.54 m, IDM 29.54 m (+0.0 %)
      settled gap at 30 m/s: profile 91.75 m, IDM 91.82 m (+0.1 %)
    Settled gaps weighted 20 per unit relative error, the one at 20 m/s 3 times more; the standstill gap as a settled one.
    Run SUMO at the same step length with the option step-method.ballistic on.
    -->
    <vType id="BMW_I3@ACC-S" carFollowModel="IDM" accel="2.1095" decel="1.6449" emergencyDecel="9.0000" tau="1.1930" minGap="5.2675" maxSpeed="30.4706" delta="8.4973" stepping="0.1" speedFactor="1" speedDev="0" length="4.5"/>
    <!--
    MetaFollower vType for TESLA_MODEL3@ACC-L: personalised, model lstm_idm-20261224182239-65988fe7.
    IDM fitted by least squares to the profile's manoeuvres (plain IDM stepped as SUMO
    does: one evaluation per step, ballistic position update); fit error:
      RMS spacing 2.593 m, RMS speed 0.308 m/s over all;
      constant_5: spacing 1.502 m, speed 0.226 m/s
      constant_10: spacing 2.508 m, speed 0.254 m/s
      constant_20: spacing 2.500 m, speed 0.294 m/s
      constant_30: spacing 4.746 m, speed 0.373 m/s
      stop: spacing 0.672 m, speed 0.146 m/s
      start: spacing 3.229 m, speed 0.443 m/s
      brake_2: spacing 1.308 m, speed 0.397 m/s
      brake_4: spacing 1.050 m, speed 0.413 m/s
      brake_6: spacing 1.105 m, speed 0.419 m/s
      step: spacing 0.379 m, speed 0.092 m/s
      settled gap at 5 m/s: profile 16.46 m, IDM 16.25 m (-1.3 %)
      settled gap at 10 m/s: profile 27.76 m, IDM 27.53 m (-0.8 %)
      settled gap at 20 m/s: profile 55.44 m, IDM 55.45 m (+0.0 %)
    Settled gaps weighted 20 per unit relative error, the one at 20 m/s 3 times more; the standstill gap as a settled one.
    Run SUMO at the same step length with the option step-method.ballistic on.
    -->
    <vType id="TESLA_MODEL3@ACC-L" carFollowModel="IDM" accel="1.3358" decel="0.9154" emergencyDecel="9.0000" tau="2.2181" minGap="5.1546" maxSpeed="30.3545" delta="3.8195" stepping="0.1" speedFactor="1" speedDev="0" length="4.5"/>
    <!--
    MetaFollower vType for JAGUAR_I_PACE@ACC-L: personalised, model lstm_idm-20261224182239-65988fe7.
    IDM fitted by least squares to the profile's manoeuvres (plain IDM stepped as SUMO
    does: one evaluation per step, ballistic position update); fit error:
      RMS spacing 1.944 m, RMS speed 0.270 m/s over all;
      constant_5: spacing 1.123 m, speed 0.176 m/s
      constant_10: spacing 0.740 m, speed 0.076 m/s
      constant_20: spacing 0.079 m, speed 0.002 m/s
      constant_30: spacing 1.193 m, speed 0.140 m/s
      stop: spacing 0.133 m, speed 0.044 m/s
      start: spacing 6.716 m, speed 0.867 m/s
      brake_2: spacing 0.834 m, speed 0.254 m/s
      brake_4: spacing 0.737 m, speed 0.298 m/s
      brake_6: spacing 0.542 m, speed 0.249 m/s
      step: spacing 1.069 m, speed 0.086 m/s
      settled gap at 5 m/s: profile 14.31 m, IDM 13.27 m (-7.3 %)
      settled gap at 10 m/s: profile 19.28 m, IDM 19.42 m (+0.7 %)
      settled gap at 20 m/s: profile 31.87 m, IDM 31.97 m (+0.3 %)
    Settled gaps weighted 20 per unit relative error, the one at 20 m/s 3 times more; the standstill gap as a settled one.
    Run SUMO at the same step length with the option step-method.ballistic on.
    -->
    <vType id="JAGUAR_I_PACE@ACC-L" carFollowModel="IDM" accel="1.7203" decel="1.2936" emergencyDecel="9.0000" tau="1.2305" minGap="7.1135" maxSpeed="30.3525" delta="10.0000" stepping="0.1" speedFactor="1" speedDev="0" length="4.5"/>
</additional>
