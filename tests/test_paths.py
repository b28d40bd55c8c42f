import numpy as np
import pytest

from vsaa.conventions import world_from_body_rotation
from vsaa.paths import (
    G_MPS2,
    OwnPathOptions,
    closest_approach,
    encounter_from_cpa,
    encounter_from_geometry,
    intruder_track,
    own_trajectory,
)


@pytest.fixture(scope="module", params=["sinusoidal", "zigzag"])
def path(request):
    return own_trajectory(OwnPathOptions(kind=request.param))


def test_length_and_rate(path):
    assert len(path) >= 7000
    assert np.allclose(np.diff(path.t_s), 0.01)
    assert path.t_s[-1] >= 70.0


def test_velocity_is_derivative_of_position(path):
    fd = (path.pos_ned_m[2:] - path.pos_ned_m[:-2]) / (path.t_s[2:] - path.t_s[:-2])[:, None]
    err = np.abs(fd - path.vel_ned_mps[1:-1])
    assert err.max() < 2e-3  # central differences at 100 Hz on a smooth path
    speed = np.linalg.norm(path.vel_ned_mps, axis=1)
    assert np.allclose(speed, 25.0, atol=1e-9)


def test_acceleration_is_derivative_of_velocity(path):
    fd = np.gradient(path.vel_ned_mps, path.t_s, axis=0)
    assert np.abs(fd - path.acc_ned_mps2)[2:-2].max() < 0.05


def test_coordinated_turn_relation(path):
    # tan(bank) = V * yaw_rate / g, with the yaw rate measured from the velocity vector.
    v = path.vel_ned_mps
    track = np.unwrap(np.arctan2(v[:, 1], v[:, 0]))
    yaw_rate = np.gradient(track, path.t_s)
    lhs = np.tan(path.roll_rad)
    rhs = 25.0 * yaw_rate / G_MPS2
    assert np.abs(lhs - rhs)[2:-2].max() < 5e-3
    # Attitude consistent with the trajectory: nose along the velocity.
    assert np.allclose(np.unwrap(path.yaw_rad), track, atol=1e-9)


def test_bank_and_roll_rate_bounded(path):
    assert np.degrees(np.abs(path.roll_rad)).max() <= 30.0 + 1e-9
    roll_rate = np.degrees(np.gradient(path.roll_rad, path.t_s))
    assert np.abs(roll_rate).max() <= 30.0 + 1e-6
    assert np.degrees(np.abs(path.roll_rad)).max() > 10  # it really turns


def test_body_rates_match_attitude_kinematics(path):
    # Integrate the body rates and compare with the attitude (small steps, exponential map).
    R = world_from_body_rotation(path.roll_rad, path.pitch_rad, path.yaw_rad)
    i = 1234
    dt = path.t_s[i + 1] - path.t_s[i]
    w = 0.5 * (path.body_rates_radps[i] + path.body_rates_radps[i + 1]) * dt
    W = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
    R_next = R[i] @ (np.eye(3) + W + W @ W / 2)
    assert np.abs(R_next - R[i + 1]).max() < 1e-4


def test_sinusoid_lateral_offset():
    tr = own_trajectory(OwnPathOptions(kind="sinusoidal", amplitude_m=40, period_s=20))
    assert np.allclose(tr.pos_ned_m[:, 1], 40 * np.sin(2 * np.pi * tr.t_s / 20), atol=1e-9)
    assert np.allclose(tr.pos_ned_m[:, 2], -120.0)


def test_turbulence_is_seeded_and_bounded():
    a = own_trajectory(OwnPathOptions(kind="sinusoidal", turbulence_deg=1.0, seed=3))
    b = own_trajectory(OwnPathOptions(kind="sinusoidal", turbulence_deg=1.0, seed=3))
    c = own_trajectory(OwnPathOptions(kind="sinusoidal"))
    assert np.array_equal(a.roll_rad, b.roll_rad)
    d = np.degrees(a.roll_rad - c.roll_rad)
    assert 0.5 < d.std() < 1.5


@pytest.mark.parametrize("kind", ["straight", "sinusoidal"])
@pytest.mark.parametrize("rel_heading, miss_angle", [(180, 0), (90, 90), (20, 200)])
def test_encounter_passes_at_requested_cpa(kind, rel_heading, miss_angle):
    own = own_trajectory(OwnPathOptions(kind=kind))
    intr = encounter_from_cpa(own, t_cpa_s=35.0, miss_distance_m=120.0, miss_angle_deg=miss_angle,
                              rel_heading_deg=rel_heading, speed_mps=45.0)
    t, d, _ = closest_approach(own, intr)
    if kind == "straight":
        assert t == pytest.approx(35.0, abs=0.01)
        assert d == pytest.approx(120.0, abs=1e-6)
    else:  # the own aircraft turns, so the stationary point is only approximately the minimum
        assert t == pytest.approx(35.0, abs=0.5)
        assert d == pytest.approx(120.0, rel=0.02)
    i = round(35.0 * 100)
    assert np.linalg.norm(intr.pos_ned_m[i] - own.pos_ned_m[i]) == pytest.approx(120.0, abs=1e-6)
    assert np.allclose(np.linalg.norm(intr.vel_ned_mps, axis=1), 45.0)


def test_miss_angle_directions():
    own = own_trajectory(OwnPathOptions(kind="straight"))
    above = encounter_from_cpa(own, t_cpa_s=20, miss_distance_m=50, miss_angle_deg=0)
    right = encounter_from_cpa(own, t_cpa_s=20, miss_distance_m=50, miss_angle_deg=90)
    rel_a = above.pos_ned_m[2000] - own.pos_ned_m[2000]
    rel_r = right.pos_ned_m[2000] - own.pos_ned_m[2000]
    assert rel_a[2] == pytest.approx(-50)  # above = negative down
    assert rel_r[1] == pytest.approx(50)   # right of a north-flying own aircraft = east


def test_encounter_from_geometry():
    own = own_trajectory(OwnPathOptions(kind="straight", heading_deg=30))
    intr = encounter_from_geometry(own, range_m=1000, azimuth_deg=10, elevation_deg=5, rel_heading_deg=180)
    rel = intr.pos_ned_m[0] - own.pos_ned_m[0]
    assert np.linalg.norm(rel) == pytest.approx(1000)
    assert np.degrees(np.arctan2(rel[1], rel[0])) == pytest.approx(40)
    assert np.degrees(np.arcsin(-rel[2] / 1000)) == pytest.approx(5)
    assert np.degrees(intr.yaw_rad[0]) == pytest.approx(-150)


def test_intruder_double_integrator():
    t = np.arange(0, 10, 0.01)
    tr = intruder_track([0, 0, -100], [50, 0, 0], t)
    assert np.allclose(tr.pos_ned_m[:, 0], 50 * t)
    noisy = intruder_track([0, 0, -100], [50, 0, 0], t, accel_noise_mps2=1.0, seed=1)
    fd = np.diff(noisy.pos_ned_m, axis=0) / 0.01
    assert np.allclose(fd, noisy.vel_ned_mps[:-1] + 0.5 * noisy.acc_ned_mps2[:-1] * 0.01)


def test_bad_path_options():
    with pytest.raises(ValueError, match="speed_mps"):
        OwnPathOptions(speed_mps=-1)
    with pytest.raises(ValueError, match="amplitude_m"):
        OwnPathOptions(kind="sinusoidal", amplitude_m=500, period_s=10)
    with pytest.raises(ValueError, match="kind"):
        OwnPathOptions(kind="loop")
    with pytest.raises(ValueError, match="elevation_deg"):
        encounter_from_geometry(own_trajectory(OwnPathOptions(duration_s=1)), range_m=10, azimuth_deg=0,
                                elevation_deg=95)
