"""MJCF of the scene, generated per object: table, mocap two-finger gripper, striker, cameras.

Frames: the table top is z = 0, the object stands at the origin (its body frame at the bottom
centre, balls at their centre). The gripper ("hand", a mocap body) carries two fingers on
slide joints `finger_l` / `finger_r`; joint value q = distance (m) of the finger's inner pad
face from the hand axis, so the aperture is q_l + q_r. Each finger is pushed by a force motor
(ctrl > 0 closes, N) and carries a touch sensor on its pad (N) and a joint-position encoder (m).
The striker is a hammer head on a slide joint along +x at the object's strike height.
Cameras `view0..3` look at the object from four azimuths and elevations.

A soft object (`ObjectSpec.stiffness`, N/m) touches the fingers and the table through a linear
contact spring of that stiffness: MuJoCo's soft constraints are acceleration-level, so the
direct-form solref is converted from N/m with the pad-object pair's inverse mass, at constant
impedance (see `soft_contact`); the pad then sinks in by F / k per finger, and the squeeze of a
grasp is the object's compliance.

Collision groups (contype / conaffinity bits): 1 table, 2 striker, 4 fingers, 8 bells; the
object collides with all of them, bells only with the object and each other, so fingers and
striker never touch the table. Bells and striker have condim 1 (frictionless: their contact
forces are normal forces) and a higher priority; contact sensors `c_hammer`, `c_bell<b>` give
their net contact force every step.
"""

from __future__ import annotations

import math

from sim.mujoco.objects import ObjectSpec

TIMESTEP = 0.002
WALL = 0.003            # m, wall thickness of cups and bottles
N_WALL = 10             # box segments per hollow cylinder
BELL_RADIUS = 0.0065
BELL_MASS = 0.004
HAND_PARK = (0.0, 0.0, 1.0)
STRIKER_X0 = -0.6       # world x of the striker joint origin (parked: q = 0)
VIEWS = ((30.0, 22.0), (120.0, 35.0), (210.0, 22.0), (300.0, 55.0))   # azimuth, elevation deg
VIEW_DISTANCE = 0.34
OBJ_AFFINITY = 15
FINGER_MASS = 0.05      # kg, each finger body
FINGER_ARMATURE = 0.05  # kg, reflected inertia of each finger's slide drive
SOFT_IMPEDANCE = 0.9    # constant solimp of soft contacts (d0 = dmax, so force is linear)


def _rgba(c) -> str:
    return " ".join(f"{v:.3f}" for v in c)


def grasp_height(spec: ObjectSpec) -> float:
    return {"ball": spec.radius, "cup": 0.45 * spec.height, "can": 0.5 * spec.height,
            "bottle": 0.35 * spec.height}[spec.shape]


def strike_height(spec: ObjectSpec) -> float:
    return {"ball": spec.radius, "cup": 0.6 * spec.height, "can": 0.5 * spec.height,
            "bottle": 0.5 * spec.height}[spec.shape]


def soft_contact(stiffness: float, mass: float) -> tuple[tuple[float, float], tuple[float, ...]]:
    """(solref, solimp) making a finger pad press into an object of `mass` (kg) as a linear
    spring of `stiffness` (N/m), critically damped for the finger's moving mass.

    MuJoCo's contact is a reference acceleration -b v - k d r (direct solref: k = -solref[0] /
    dmax^2, b = -solref[1] / dmax) imposed through the regulariser R = (1 - d) / d * A, where A is
    the pair's approximate inverse mass (the sum of the two bodies' translational
    `body_invweight0`). At rest the force is k d^2 r / ((1 - d) A): with constant impedance
    d = dmax the contact force is linear in the penetration, and solref[0] = -K (1 - d) A gives
    K N/m. A for the pad-object pair: 1 / mass (free body) plus 1 / (3 m_f) for a finger on its
    slide joint (MuJoCo averages the three translational directions; m_f = mass + armature).
    The table pair has the smaller A = 1 / mass, so there the same solref is K A_pad / A_table
    (stiffer; it only carries the object's weight)."""
    d = SOFT_IMPEDANCE
    m_f = FINGER_MASS + FINGER_ARMATURE
    inv_mass = 1.0 / mass + 1.0 / (3.0 * m_f)
    damping = 2.0 * math.sqrt(stiffness * m_f)
    return ((-stiffness * (1 - d) * inv_mass, -damping * (1 - d) * inv_mass),
            (d, d, 0.001, 0.5, 2.0))


def _contact(spec: ObjectSpec) -> str:
    base = f'friction="{spec.friction:.3f} 0.005 0.0001" contype="1" conaffinity="{OBJ_AFFINITY}"'
    if spec.stiffness is not None:
        # Compliant contact (soft_contact); priority 1 makes the object's solref/solimp (not a
        # mix with the pad's or the table's) govern its contacts; the striker (priority 2)
        # keeps its own.
        (k, b), imp = soft_contact(spec.stiffness, spec.mass)
        base += (f' priority="1" solref="{k:.4f} {b:.4f}"'
                 f' solimp="{" ".join(f"{v:g}" for v in imp)}"')
    return base


def _hollow(spec: ObjectSpec, top: float, closed: bool, mass_each: float) -> list[str]:
    r, c = spec.radius, _contact(spec)
    chord = 2 * r * math.tan(math.pi / N_WALL) * 1.02
    geoms = []
    for k in range(N_WALL):
        a = 2 * math.pi * (k + 0.5) / N_WALL   # flat faces towards the fingers (+-y)
        x, y = (r - WALL / 2) * math.cos(a), (r - WALL / 2) * math.sin(a)
        geoms.append(
            f'<geom name="wall{k}" type="box" size="{WALL / 2:.4f} {chord / 2:.4f} {top / 2:.4f}"'
            f' pos="{x:.4f} {y:.4f} {top / 2:.4f}" euler="0 0 {math.degrees(a):.2f}"'
            f' rgba="{_rgba(spec.rgba)}" mass="{mass_each:.5f}" {c}/>'.replace(
                'contype="1" conaffinity="15"', 'contype="0" conaffinity="14"'))
    geoms.append(f'<geom name="bottom" type="cylinder" size="{r:.4f} {WALL / 2:.4f}"'
                 f' pos="0 0 {WALL / 2:.4f}" rgba="{_rgba(spec.rgba)}"'
                 f' mass="{mass_each:.5f}" {c}/>')
    if closed:
        geoms.append(f'<geom name="shoulder" type="cylinder" size="{r:.4f} {WALL / 2:.4f}"'
                     f' pos="0 0 {top - WALL / 2:.4f}" rgba="{_rgba(spec.rgba)}"'
                     f' mass="{mass_each:.5f}" {c}/>')
    return geoms


def _object_geoms(spec: ObjectSpec) -> list[str]:
    c, rgba = _contact(spec), _rgba(spec.rgba)
    if spec.shape == "ball":
        return [f'<geom name="ball" type="sphere" size="{spec.radius:.4f}" rgba="{rgba}"'
                f' mass="{spec.mass:.4f}" {c}/>']
    if spec.shape == "can":
        r, h = spec.radius, spec.height
        label = _rgba(spec.label_rgba or spec.rgba)
        return [f'<geom name="can" type="cylinder" size="{r:.4f} {h / 2:.4f}" pos="0 0 {h / 2:.4f}"'
                f' rgba="{rgba}" mass="{spec.mass:.4f}" {c}/>',
                f'<geom name="label" type="cylinder" size="{r + 0.0008:.4f} {0.3 * h:.4f}"'
                f' pos="0 0 {h / 2:.4f}" rgba="{label}" contype="0" conaffinity="0" mass="0"/>']
    if spec.shape == "cup":
        return _hollow(spec, spec.height, False, spec.mass / (N_WALL + 1))
    body = 0.8 * spec.height
    geoms = _hollow(spec, body, True, 0.9 * spec.mass / (N_WALL + 2))
    neck_h = spec.height - body
    geoms.append(f'<geom name="neck" type="cylinder"'
                 f' size="{0.4 * spec.radius:.4f} {neck_h / 2:.4f}"'
                 f' pos="0 0 {body + neck_h / 2:.4f}" rgba="{rgba}" mass="{0.1 * spec.mass:.5f}"'
                 f' {c}/>')
    return geoms


def _bells(spec: ObjectSpec) -> list[str]:
    out = []
    inner = spec.radius - WALL - BELL_RADIUS - 0.002
    for b in range(spec.n_bells):
        a = 2 * math.pi * b / max(spec.n_bells, 1)
        x, y = 0.5 * inner * math.cos(a), 0.5 * inner * math.sin(a)
        z = WALL + BELL_RADIUS + 0.001 + 2.2 * BELL_RADIUS * (b % 3)
        out.append(
            f'<body name="bell{b}" pos="{x:.4f} {y:.4f} {z:.4f}"><freejoint name="bell{b}"/>'
            f'<geom name="bell{b}" type="sphere" size="{BELL_RADIUS}" mass="{BELL_MASS}"'
            f' rgba="0.85 0.7 0.2 1" contype="8" conaffinity="8" condim="1" priority="1"'
            f' solref="0.004 1"/></body>')
    return out


def _cameras() -> list[str]:
    out = []
    for k, (az, el) in enumerate(VIEWS):
        a, e = math.radians(az), math.radians(el)
        x = VIEW_DISTANCE * math.cos(e) * math.cos(a)
        y = VIEW_DISTANCE * math.cos(e) * math.sin(a)
        z = VIEW_DISTANCE * math.sin(e) + 0.05
        out.append(f'<camera name="view{k}" mode="targetbody" target="object"'
                   f' pos="{x:.4f} {y:.4f} {z:.4f}" fovy="38"/>')
    return out


def _contact_sensors(spec: ObjectSpec) -> str:
    """Net contact force (N, world frame) on the hammer and on each bell, in that order."""
    names = ["hammer"] + [f"bell{b}" for b in range(spec.n_bells)]
    return "\n    ".join(f'<contact name="c_{n}" geom1="{n}" data="force" reduce="netforce"/>'
                          for n in names)


def build_mjcf(spec: ObjectSpec) -> str:
    """The full MJCF text of the scene holding `spec`."""
    z0 = spec.radius if spec.shape == "ball" else 0.0
    gz, sz = grasp_height(spec), strike_height(spec)
    finger = ('contype="4" conaffinity="0" friction="1.0 0.005 0.0001" rgba="0.2 0.2 0.22 1"'
              f' mass="{FINGER_MASS}"')
    return f"""<mujoco model="saguri_{spec.object_id}">
  <option timestep="{TIMESTEP}" integrator="implicitfast" gravity="0 0 -9.81" iterations="30"
          ls_iterations="10"/>
  <default><geom solref="0.004 1" solimp="0.95 0.99 0.001"/></default>
  <visual><headlight ambient="0.35 0.35 0.35" diffuse="0.5 0.5 0.5" specular="0.1 0.1 0.1"/>
    <quality shadowsize="0"/><global offwidth="128" offheight="128"/></visual>
  <worldbody>
    <light name="top" pos="0.1 -0.2 1.2" dir="-0.1 0.2 -1" diffuse="0.6 0.6 0.6"
           castshadow="false" directional="true"/>
    <geom name="table" type="box" size="0.5 0.5 0.02" pos="0 0 -0.02" rgba="0.45 0.33 0.22 1"
          contype="1" conaffinity="1" friction="0.8 0.005 0.0001"/>
    <body name="object" pos="0 0 {z0:.4f}"><freejoint name="object"/>
      {chr(10).join('      ' + g for g in _object_geoms(spec)).strip()}
    </body>
    {chr(10).join('    ' + b for b in _bells(spec)).strip()}
    {chr(10).join('    ' + c for c in _cameras()).strip()}
    <body name="hand" mocap="true" pos="{HAND_PARK[0]} {HAND_PARK[1]} {HAND_PARK[2]}">
      <geom name="palm" type="box" size="0.015 0.09 0.01" pos="0 0 0.035"
            rgba="0.3 0.3 0.32 1" contype="0" conaffinity="0"/>
      <body name="finger_l"><joint name="finger_l" type="slide" axis="0 1 0"
            range="0 0.08" damping="3" armature="{FINGER_ARMATURE}"/>
        <geom name="pad_l" type="box" size="0.012 0.005 0.02" pos="0 0.005 0" {finger}/>
        <site name="touch_l" type="box" size="0.0125 0.0065 0.0205" pos="0 0.005 0"/>
      </body>
      <body name="finger_r"><joint name="finger_r" type="slide" axis="0 -1 0"
            range="0 0.08" damping="3" armature="{FINGER_ARMATURE}"/>
        <geom name="pad_r" type="box" size="0.012 0.005 0.02" pos="0 -0.005 0" {finger}/>
        <site name="touch_r" type="box" size="0.0125 0.0065 0.0205" pos="0 -0.005 0"/>
      </body>
    </body>
    <body name="striker" pos="{STRIKER_X0} 0 {sz:.4f}">
      <joint name="striker" type="slide" axis="1 0 0" range="0 0.6" damping="0.02"/>
      <geom name="hammer" type="sphere" size="0.012" mass="0.08" rgba="0.6 0.6 0.6 1"
            contype="2" conaffinity="0" condim="1" priority="2"/>
    </body>
  </worldbody>
  <equality>
    <weld name="hold" body1="hand" body2="object" active="false" solref="0.004 1"/>
  </equality>
  <actuator>
    <motor name="finger_l" joint="finger_l" gear="-1" ctrlrange="-30 30"/>
    <motor name="finger_r" joint="finger_r" gear="-1" ctrlrange="-30 30"/>
  </actuator>
  <sensor>
    <jointpos name="finger_l" joint="finger_l"/><jointpos name="finger_r" joint="finger_r"/>
    <touch name="touch_l" site="touch_l"/><touch name="touch_r" site="touch_r"/>
    {_contact_sensors(spec)}
  </sensor>
  <!-- grasp height {gz:.4f} m -->
</mujoco>
"""
