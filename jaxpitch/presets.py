"""Physical constants and published numbers: the one place they live.

Every number the model uses is defined here with its source. Other modules
import from this module and never write a physical constant of their own.

Sources
-------
- [P] the paper: "Simulation analysis of the influenced motion from ball mass
  and shape in baseball pitching" (``../shared/seed/000_2dcff3c9235ebe5e.txt``),
  Tables 1-2 and section 3 "Simulation Condition".
- [dL] de Leva P. (1996) Adjustments to Zatsiorsky-Seluyanov's segment inertia
  parameters. J. Biomech. 29(9):1223-1230, Table 4 (male): segment lengths and
  longitudinal centre-of-mass positions.
- [DC] Drillis R., Contini R. (1966) Body segment parameters, as tabulated in
  Winter D.A. (2009) Biomechanics and Motor Control of Human Movement, 4th ed.,
  Fig. 4.1: segment lengths as fractions of body height H.
- [ISO] ISO 80000-3 standard gravity 9.80665 m/s^2; the paper and the issue use
  9.81 m/s^2, which we keep.
"""

from __future__ import annotations

# --------------------------------------------------------------------------
# World
# --------------------------------------------------------------------------
#: Gravitational acceleration in the world frame (z up) [m/s^2]. Value of the
#: issue / common engineering practice (9.81); ISO standard is 9.80665.
GRAVITY = (0.0, 0.0, -9.81)

#: Air density at 20 C, sea level [kg/m^3] (ISA / CRC Handbook).
AIR_DENSITY = 1.204

#: Distance from the pitcher's plate to home plate [m] (MLB Official Rules 2.01:
#: 60 ft 6 in).
PITCH_DISTANCE = 18.44

# --------------------------------------------------------------------------
# Paper, section 3 "Simulation Condition"
# --------------------------------------------------------------------------
#: Duration of the initial motion, take-back to follow-through [s] [P].
MOTION_DURATION = 0.860061
#: Time step of the inverse-dynamics calculation [s] [P].
TIME_STEP = 0.00286687
#: Number of samples on the paper's grid: 0.860061 / 0.00286687 = 300 steps.
N_SAMPLES = 301
#: Release-speed threshold of the ball-velocity penalty [m/s] [P].
RELEASE_SPEED_THRESHOLD = 35.0
#: Torque thresholds of the joint-torque penalty [N m] [P].
WRIST_TORQUE_THRESHOLD = 10.0
ELBOW_TORQUE_THRESHOLD = 50.0
#: Ratio v0 : (terms 2..5) of the weight-normalisation rule [P], i.e. the five
#: terms stand 1 : 1 : 1 : 3 : 2 at the initial motion.
WEIGHT_RATIOS = (1.0, 1.0, 1.0, 3.0, 2.0)
#: Onset widths of the penalties' C2 squared hinges [ours; the paper gives no
#: penalty shape]: (release speed [m/s], joint angle [deg], joint torque [N m]).
#: Below the width the penalty grows as x^3 / (3 s), above it as x^2 - s x + s^2/3,
#: so it is twice continuously differentiable; docs/model.md has the evidence
#: (BFGS stalls on the plain max(0, x)^2, whose curvature jumps).
PENALTY_ONSET = (0.1, 1.0, 1.0)

# --------------------------------------------------------------------------
# Paper, Table 1: physical data for the upper limb
# --------------------------------------------------------------------------
# Mass [kg] and inertia tensor entries (Hxx, Hyy, Hzz, Hxy, Hyz, Hxz) [kg m^2],
# exactly as printed. We read them as the entries of the inertia matrix about
# the segment's centre of mass in the segment frame (off-diagonals are the
# matrix entries, i.e. minus the products of inertia), see docs/model.md.
# Note: the humerus row violates the triangle inequality (Hxx + Hzz < Hyy), so
# no real mass distribution has it; it is still positive definite, so kinetic
# energy stays positive. We use it as printed (the issue asks for Table 1
# exactly) and say so in docs/model.md.
HUMERUS_MASS = 1.934663
HUMERUS_INERTIA = (2.2021262e-3, 1.21482978e-2, 1.24127924e-3, 1.81309e-5, -6.0618e-6, -4.24122e-5)
FOREARM_MASS = 1.127990
FOREARM_INERTIA = (8.025930e-4, 5.7933046e-3, 5.9546091e-3, 8.304e-7, 6.455e-7, 9.38436e-5)
HAND_MASS = 0.3454527
HAND_INERTIA = (2.081984e-4, 4.655006e-4, 5.049077e-4, -1.5749e-6, -2.3634e-6, -1.19011e-5)

# --------------------------------------------------------------------------
# Paper, Table 2: ball data
# --------------------------------------------------------------------------
#: name -> (mass [kg], radius [m] (American football: (half-length, radius)),
#: volume [m^3], density [kg/m^3], (Hxx, Hyy, Hzz) [kg m^2]) exactly as printed
#: (units converted from g, cm, cm^3, g/cm^3).
TABLE2 = {
    "baseball": (0.1418, 0.03630, 200.36e-6, 707.7, (7.4739e-5, 7.4739e-5, 7.4739e-5)),
    "golf": (0.04592, 0.02113, 39.517e-6, 1162.0, (8.2040e-6, 8.2040e-6, 8.2040e-6)),
    "tennis": (0.05759, 0.03255, 144.36e-6, 398.7, (2.4397e-5, 2.4397e-5, 2.4397e-5)),
    "japanese_baseball": (0.1360, 0.03600, 195.43e-6, 695.9, (7.0502e-5, 7.0502e-5, 7.0502e-5)),
    "softball": (0.1914, 0.04775, 456.05e-6, 419.7, (1.7450e-4, 1.7450e-4, 1.7450e-4)),
    "handball": (0.4500, 0.09390, 3468.1e-6, 129.8, (1.5871e-3, 1.5871e-3, 1.5871e-3)),
    "american_football": (0.4250, (0.1430, 0.0850), 2733.0e-6, 155.5, (1.4867e-3, 1.0849e-3, 1.4867e-3)),
    "basketball": (0.6250, 0.1218, 7568.9e-6, 82.58, (3.7060e-3, 3.7060e-3, 3.7060e-3)),
}
#: The order of Table 2 (and of every sweep output).
BALL_ORDER = tuple(TABLE2)

# --------------------------------------------------------------------------
# Anthropometry
# --------------------------------------------------------------------------
#: Reference stature of de Leva's male sample [m] [dL]; the default subject.
DE_LEVA_STATURE = 1.741
#: Segment masses as fractions of body mass, male [dL] Table 4: upper arm, forearm, hand. Used only
#: to scale the arm to a pitcher's body mass when an import is validated (the model keeps Table 1's).
DE_LEVA_MASS_FRACTIONS = (0.0271, 0.0162, 0.0061)
#: Segment lengths at the reference stature [m] [dL Table 4, male]:
#: upper arm (shoulder joint centre - elbow joint centre), forearm (elbow -
#: wrist joint centre), hand (wrist joint centre - 3rd metacarpale, MET3).
UPPER_ARM_LENGTH = 0.2817
FOREARM_LENGTH = 0.2689
HAND_LENGTH = 0.0862
#: Longitudinal centre of mass, fraction of segment length from the proximal
#: end [dL Table 4, male].
UPPER_ARM_COM_FRACTION = 0.5772
FOREARM_COM_FRACTION = 0.4574
HAND_COM_FRACTION = 0.7900
#: Trunk geometry as fractions of stature H [DC]: shoulder height 0.818 H,
#: hip (greater trochanter) height 0.530 H, shoulder width 0.259 H, hip width
#: 0.191 H. The hip-to-shoulder offset of the model (opposite hip to throwing
#: shoulder) uses the height difference and half of each width.
SHOULDER_HEIGHT_FRACTION = 0.818
HIP_HEIGHT_FRACTION = 0.530
SHOULDER_WIDTH_FRACTION = 0.259
HIP_WIDTH_FRACTION = 0.191
#: Half thickness of the palm: distance from the hand's long axis to the palm
#: surface [m]. Hand thickness at the metacarpals is about 30 mm for adult
#: males (Greiner T.M. (1991) Hand anthropometry of U.S. Army personnel,
#: Natick TR-92/011, "hand thickness at metacarpale" mean 30.0 mm).
PALM_HALF_THICKNESS = 0.015
#: Densities of the upper arm and forearm [kg/m^3] (Dempster 1955, as tabulated by Winter 2009,
#: Table 4.1: 1.07 and 1.13 g/cm^3); only for the exports' display capsules (jaxpitch.export).
ARM_SEGMENT_DENSITIES = (1070.0, 1130.0)
#: Where along the hand the ball is gripped, as a fraction of HAND_LENGTH from
#: the wrist: at the metacarpal heads (MET3), where a pitcher's fingers wrap
#: the ball. Modelling choice, see docs/model.md.
BALL_GRIP_FRACTION = 1.0
#: Hand end point ("end of hand" of the paper's velocity graphs): the tip of
#: the middle finger, at 0.108 H from the wrist [DC hand length].
HAND_END_FRACTION_OF_STATURE = 0.108
#: Candidate "end of hand" points of the paper's velocity graphs (the paper does
#: not define it), as distances from the wrist joint centre in fractions of
#: stature: the metacarpal heads (MET3, de Leva's hand length 0.0862 m at
#: 1.741 m), the palm centre (half-way along the metacarpals, ours) and the
#: middle fingertip (Drillis & Contini hand length, the default).
HAND_END_POINTS = {
    "metacarpal_heads": HAND_LENGTH / DE_LEVA_STATURE,
    "palm_centre": 0.5 * HAND_LENGTH / DE_LEVA_STATURE,
    "fingertip": HAND_END_FRACTION_OF_STATURE,
}


# --------------------------------------------------------------------------
# Balls and ball flight (appended for jaxpitch/balls.py and jaxpitch/flight.py)
# --------------------------------------------------------------------------
#: Reference speed [m/s] at which the paper's linear air friction F = -k v is
#: matched to quadratic drag 0.5 rho Cd A v^2, i.e. k = 0.5 rho Cd A v_ref.
#: We take the paper's release-speed threshold, 35.0 m/s [P] (modelling choice).
LINEAR_DRAG_REFERENCE_SPEED = RELEASE_SPEED_THRESHOLD

#: Drag coefficient Cd [-] of each ball of Table 2, referred to the frontal area
#: pi r^2 (American football: pi b^2, flying nose first), at speeds near 35 m/s.
#: These are literature values as commonly cited; Cd depends on the Reynolds
#: number, spin and seam orientation, so each is a single representative number.
DRAG_COEFFICIENTS = {
    # Adair R.K. (2002) The Physics of Baseball, 3rd ed., HarperCollins, ch. 2:
    # drag curve of a baseball, Cd ~0.35 at 70-80 mph (31-36 m/s).
    "baseball": 0.35,
    # Bearman P.W., Harvey J.K. (1976) Golf ball aerodynamics, Aeronautical
    # Quarterly 27:112-122: dimpled ball past the drag crisis, Cd ~0.25.
    "golf": 0.25,
    # Mehta R.D., Pallis J.M. (2001) The aerodynamics of a tennis ball, Sports
    # Engineering 4:177-189: new balls, Cd ~0.55 for Re 1e5-2.5e5.
    "tennis": 0.55,
    # Japanese rubber baseball (nanshiki): no measured value found; ASSUMED equal
    # to the baseball (same size, moulded seam pattern), Adair (2002) as above.
    "japanese_baseball": 0.35,
    # Kensrud J.R., Smith L.V. (2010) In situ drag measurements of sports balls,
    # Procedia Engineering 2:2437-2442: softballs, Cd ~0.4 at pitch speeds
    # (approximate value read from their results; not re-checked here).
    "softball": 0.40,
    # Handball: no measured value found; the sub-critical smooth-sphere value
    # Cd ~0.47 (Achenbach E. (1972) J. Fluid Mech. 54:565-575; White F.M.,
    # Fluid Mechanics, Fig. 7.16). At 35 m/s Re ~4e5, near the drag crisis, so
    # this is an upper estimate.
    "handball": 0.47,
    # Rae W.J., Streit R.J. (2002) Wind-tunnel measurements of the aerodynamic
    # loads on an American football, Sports Engineering 5:165-172: spiral pass,
    # small angle of attack, Cd ~0.15 on the cross-section pi b^2.
    "american_football": 0.15,
    # Okubo H., Hubbard M. (2006) Dynamics of the basketball shot with
    # application to the free throw, J. Sports Sci. 24(12):1303-1314: Cd = 0.54.
    "basketball": 0.54,
}
#: Plausibility envelope of a custom ball [kg], [m], [kg/m^3]: Table 2 spans 0.046-0.625 kg,
#: radii 0.021-0.122 m and 83-1162 kg/m^3; a ball outside about 2x that (a shot put, a beach
#: ball) is outside what the paper's pitching arm model was built for, so the CLI warns.
BALL_ENVELOPE = {"mass": (0.02, 1.5), "radius": (0.015, 0.2), "density": (40.0, 2500.0)}
#: Results beyond these are flagged in report.md as outside physical ranges: release speed
#: [m/s] (the fastest pitches, ~47 m/s = 105 mph) and any joint torque [N m] (about twice the
#: largest published shoulder and elbow loads of pitchers, OBP p95 138-144 N m).
PLAUSIBLE_RELEASE_SPEED = 47.0
PLAUSIBLE_JOINT_TORQUE = 300.0
#: Default Cd of a custom sphere: sub-critical smooth sphere (Achenbach 1972).
DEFAULT_SPHERE_DRAG_COEFFICIENT = 0.47
#: Default Cd of a custom spheroid / football-like solid: the football's value.
DEFAULT_FOOTBALL_DRAG_COEFFICIENT = DRAG_COEFFICIENTS["american_football"]

# --------------------------------------------------------------------------
# Default motion: event timing and kinematics of an overhand fastball
# --------------------------------------------------------------------------
#: Ball release time within the paper's window [s] (paper Table 3: 0.6536 s).
DEFAULT_RELEASE_TIME = 0.6536
#: Event intervals relative to ball release (BR) [s], medians of the two OBP
#: fastballs 1031_2/1031_3 (../shared/data/obp/landmarks_1031.csv event times:
#: fp_10 1.1806, MER 1.3056, BR 1.3389, MIR 1.3778 s): foot contact 0.158 s
#: before BR, maximum external rotation 0.033 s before, maximum internal
#: rotation 0.039 s after. Fleisig et al. (1999) J. Biomech. 32:1371-1375 give
#: the same phase durations for adult pitchers within ~10 ms.
FOOT_CONTACT_BEFORE_RELEASE = 0.158
MER_BEFORE_RELEASE = 0.033
MIR_AFTER_RELEASE = 0.039
#: Medians over the 411 pitches of ../shared/data/obp/poi_metrics.csv [deg]
#: and [deg/s], used as keyframe values of the default motion.
OBP_MEDIAN = {
    "max_shoulder_external_rotation": 169.3,
    "shoulder_abduction_fp": 85.9,
    "shoulder_horizontal_abduction_fp": 44.0,
    "shoulder_external_rotation_fp": 47.2,
    "elbow_flexion_fp": 102.4,
    "elbow_flexion_mer": 92.6,
    "elbow_pronation_fp": 12.3,
    "torso_anterior_tilt_br": 34.7,
    "max_shoulder_internal_rotational_velo": 4533.0,
    "max_elbow_extension_velo": 2446.0,
    "max_torso_rotational_velo": 1050.0,
    "stride_length_fraction_of_height": 0.837,
}
#: Published ranges of fastball event kinematics that the default motion is
#: checked against (tests/test_motion.py) and that the main job checks the
#: optimised motions against (report.md, "Pitch events"): name -> (low, high,
#: unit, source). "OBP p5-p95" = 5th-95th percentile of the 411 fastballs of
#: ../shared/data/obp/poi_metrics.csv (Wasserberger et al. 2022, the
#: OpenBiomechanics Project; values computed once and written here).
#: Angles [deg], angular velocities [deg/s], speeds [m/s], times [s].
PUBLISHED_EVENT_RANGES = {
    "max_shoulder_external_rotation": (150.5, 184.7, "deg",
        "OBP p5-p95 of max_shoulder_external_rotation; Dillman et al. (1993) JOSPT 18:402-408: ~175 deg"),
    "shoulder_abduction_br": (83.6, 107.9, "deg",
        "the two OBP fastballs at release, 93.6 (1031_3) and 97.9 deg (1031_2), joint_angles_1031.csv, +-10 deg"),
    "elbow_flexion_fc": (79.3, 129.5, "deg",
        "OBP p5-p95 of elbow_flexion_fp (median 102.4); 80-100 deg at lead foot contact in the pitching-elbow literature"),
    "elbow_flexion_mer": (77.9, 104.5, "deg", "OBP p5-p95 of elbow_flexion_mer (median 92.6)"),
    "max_elbow_extension_velocity": (2081.0, 2872.0, "deg/s",
        "OBP p5-p95 of max_elbow_extension_velo (median 2446); 2100-2700 deg/s in the pitching-elbow literature"),
    "max_shoulder_internal_rotation_velocity": (4006.0, 7700.0, "deg/s",
        "OBP p5 of max_shoulder_internal_rotational_velo (4006) to the 7500-7700 deg/s of Seroyer et al. (2010) "
        "Sports Health 2:135-146 (Dillman et al. 1993: 'near 7000 deg/s'); definitions differ between labs"),
    "release_speed": (31.4, 40.9, "m/s",
        "Kageyama et al. (2015) J. Sports Sci. Med. 14:246-255, collegiate 35.2 +- 1.9 m/s, mean - 2 SD; "
        "OBP p95 of pitch_speed_mph (91.4 mph)"),
    "mer_before_release": (0.020, 0.050, "s",
        "Feltner & Dapena (1986) J. Appl. Biomech. 2:235: maximum external rotation ~30 ms before release; "
        "OBP 1031_2/1031_3: 33 ms"),
}
#: Shoulder internal-rotation torque and elbow varus torque of professional
#: pitchers [N m] (Fleisig G.S. et al. (1995) Am. J. Sports Med. 23:233-239:
#: 67 +- 11 and 64 +- 12 N m).
FLEISIG_SHOULDER_IR_TORQUE = 67.0
FLEISIG_ELBOW_VARUS_TORQUE = 64.0
#: Peak shoulder horizontal abduction torque after release, professionals [N m]
#: (Fleisig et al. 1995, abstract: 97 N m).
FLEISIG_SHOULDER_HORIZONTAL_ABDUCTION_TORQUE = 97.0

# --------------------------------------------------------------------------
# Joint ranges of motion [deg] for the joint-movability penalty (W3)
# --------------------------------------------------------------------------
#: (lower, upper) per arm joint theta5..theta11 in the model's sign conventions.
#: Normal active ranges: American Academy of Orthopaedic Surgeons (1965) Joint
#: Motion: Method of Measuring and Recording (AAOS), as tabulated by Greene &
#: Heckman (1994) The Clinical Measurement of Joint Motion, AAOS: shoulder
#: horizontal abduction 45 / adduction 135, abduction 180, internal rotation 70,
#: external rotation 90, elbow flexion 150, pronation 80 / supination 80, wrist
#: radial deviation 20 / ulnar deviation 30, flexion 80 / extension 70.
#: Layback: pitchers exceed the static 90 deg of external rotation; dynamic
#: maximal external rotation reaches 165-185 deg (Fleisig et al. 1995; OBP
#: median 169 deg, poi_metrics.csv), so the upper limit of theta7 is 180 deg.
#: Likewise pitchers pass the static 45 deg of horizontal abduction near foot
#: contact (OBP median of max_shoulder_horizontal_abduction 50.7 deg, pitch
#: 1031_2 53.8 deg), so theta5's lower limit is -55 deg.
JOINT_RANGES_DEG = (
    (-55.0, 135.0),   # theta5 horizontal adduction (+), pitchers' horizontal abduction
    (0.0, 180.0),     # theta6 abduction (+)
    (-70.0, 180.0),   # theta7 external rotation (+), pitchers' layback
    (0.0, 150.0),     # theta8 elbow flexion (+)
    (-80.0, 80.0),    # theta9 pronation (+) / supination (-)
    (-20.0, 30.0),    # theta10 ulnar (+) / radial (-) deviation
    (-80.0, 70.0),    # theta11 extension (+) / flexion (-)
)
#: The static external-rotation limit that the layback exceeds (AAOS) [deg].
STATIC_EXTERNAL_ROTATION_LIMIT = 90.0

# --------------------------------------------------------------------------
# Ball map (issue 16; jaxpitch/ballmap.py, python -m experiments.ball_map): default grid
# --------------------------------------------------------------------------
#: Mass range of the map's grid [kg]: Table 2 spans 0.0459 (golf) to 0.625 kg (basketball);
#: the grid goes a little beyond both ends (issue 16: 0.04-0.7 kg).
BALL_MAP_MASS_RANGE = (0.04, 0.7)
#: Grip-radius range of the map's grid [m]: Table 2 spans 0.0211 (golf) to 0.1218 m (basketball)
#: (issue 16: 0.02-0.12 m).
BALL_MAP_RADIUS_RANGE = (0.02, 0.12)
#: Points per axis of the default grid, log-spaced (8 x 8 = 64 balls per initial motion).
BALL_MAP_GRID_POINTS = 8
#: Default initial motions of the map: jaxpitch's default fastball and OBP pitch 1031_3
#: (../shared/data/obp; skipped with a warning where absent).
BALL_MAP_INITIAL_MOTIONS = ("default", "1031_3")
# ---------------------------------------------------------------- end of the ball map's block

# --------------------------------------------------------------------------
# Branches of the optima (jaxpitch/analysis.py, branch_distances / branch_labels; docs/model.md, "Branches")
# --------------------------------------------------------------------------
#: The ball whose optimum defines branch "A" [ours]: the paper's reference ball (its Graphs 1 to
#: 3 are the baseball's case alone). When a run lacks it, the first ball of the run takes its place.
BRANCH_REFERENCE_BALL = "baseball"
#: Two optima share a branch label when their RMS distance over theta5..theta11 and all samples is at
#: most this [rad] [ours]: twice the project's goal for a local adaptation (every optimum within
#: 0.2 rad RMS of the initial motion), so that optima meeting that goal are within it of each other by
#: the triangle inequality of the RMS norm and all get one label. In the default run the optima lie
#: 0.17-0.38 rad RMS apart inside a branch and 0.61-0.99 rad between branches (docs/model.md, "Branches").
BRANCH_RMS_THRESHOLD = 0.4
