"""The ES strategies of the registry: they improve, maximize, checkpoint and rank non-finite last;
hyperparameters; user strategies."""

import textwrap

import numpy as np
import pytest

from engine.checkpoint import flatten_state, load_checkpoint, save_checkpoint, unflatten_state
from engine.strategies import REGISTRY, Strategy, centered_ranks, fitness_order, make, resolve
from engine.strategies.openai_es import exponential_decay

# Every registered strategy with its defaults, plus the separable CMA-ES mode (which the
# defaults only pick for genomes over 1000 dimensions).
CASES = [(name, {}) for name in sorted(REGISTRY)] + [("cma-es", {"diagonal": True})]
CASE_IDS = [name + ("-diagonal" if kwargs else "") for name, kwargs in CASES]


def sphere(x, optimum):
    """Negated (we maximize) squared distance to the optimum."""
    return -np.sum((np.atleast_2d(x) - optimum) ** 2, axis=1)


def rastrigin(x, optimum):
    """Negated shifted Rastrigin: global maximum 0 at ``optimum``, local optima on a unit grid."""
    z = np.atleast_2d(x) - optimum
    return -(10.0 * z.shape[1] + np.sum(z**2 - 10.0 * np.cos(2.0 * np.pi * z), axis=1))


def shifted_optimum(seed, dims, low, high):
    rng = np.random.default_rng(10_000 + seed)
    return rng.uniform(low, high, dims) * rng.choice([-1.0, 1.0], dims)


def run(strategy, objective, generations):
    fitness = None
    for _ in range(generations):
        solutions = strategy.ask()
        fitness = objective(solutions)
        strategy.tell(solutions, fitness)
    return fitness


def test_registry_names():
    assert set(REGISTRY) == {"simple-es", "openai-es", "cma-es"}
    for name, cls in REGISTRY.items():
        assert issubclass(cls, Strategy) and cls.name == name


@pytest.mark.parametrize("name,kwargs", CASES, ids=CASE_IDS)
def test_improves_sphere(name, kwargs):
    # Over 100 seeds the final error was at most 1 % of the initial one for every case;
    # requiring 10 % leaves a wide margin for other seeds.
    dims = 16
    for seed in (0, 1):
        optimum = shifted_optimum(seed, dims, 0.5, 2.0)
        strategy = make(name, dims, 32, seed, **kwargs)
        initial_error = -sphere(strategy.mean, optimum)[0]
        run(strategy, lambda x, optimum=optimum: sphere(x, optimum), 40)
        final_error = -sphere(strategy.mean, optimum)[0]
        assert final_error < 0.1 * initial_error, (seed, initial_error, final_error)


@pytest.mark.parametrize("name,kwargs", CASES, ids=CASE_IDS)
def test_improves_shifted_rastrigin(name, kwargs):
    # Rastrigin's value at the distribution's mean jumps with the cosine phase while sigma is
    # still large (full CMA-ES keeps exploring), so judge the final generation's best sample and
    # average three problem instances. Over 100 other seed triples the worst average ratio was
    # 0.65 (full cma-es), 0.49 (openai-es), 0.28 (sep-cma-es), 0.26 (simple-es); the bound 0.75
    # asks for a clear improvement without being tuned to these seeds.
    dims = 10
    ratios = []
    for seed in (0, 1, 2):
        optimum = shifted_optimum(seed, dims, 0.0, 3.0)
        strategy = make(name, dims, 32, seed, **kwargs)
        initial_error = -rastrigin(strategy.mean, optimum)[0]
        last_fitness = run(strategy, lambda x, optimum=optimum: rastrigin(x, optimum), 50)
        ratios.append(-last_fitness.max() / initial_error)
        assert -strategy.best_fitness < initial_error
    assert np.mean(ratios) < 0.75, ratios


@pytest.mark.parametrize("name,kwargs", CASES, ids=CASE_IDS)
def test_fitness_is_maximized(name, kwargs):
    strategy = make(name, 4, 16, 0, **kwargs)
    run(strategy, lambda x: x[:, 0], 10)  # reward for a large first coordinate
    assert strategy.mean[0] > 0.5


@pytest.mark.parametrize("name,kwargs", CASES, ids=CASE_IDS)
def test_same_seed_same_trajectory(name, kwargs):
    optimum = shifted_optimum(5, 12, 0.0, 2.0)

    def trajectory(seed):
        strategy = make(name, 12, 16, seed, init_mean=np.full(12, 0.3), **kwargs)
        history = []
        for _ in range(8):
            solutions = strategy.ask()
            strategy.tell(solutions, rastrigin(solutions, optimum))
            history.append(solutions)
        return np.stack(history), strategy.mean

    first, mean_first = trajectory(7)
    again, mean_again = trajectory(7)
    other, _ = trajectory(8)
    np.testing.assert_array_equal(first, again)
    np.testing.assert_array_equal(mean_first, mean_again)
    assert not np.array_equal(first, other)
    np.testing.assert_array_equal(make(name, 12, 16, 7, init_mean=np.full(12, 0.3), **kwargs).mean, 0.3)


@pytest.mark.parametrize("name,kwargs", CASES, ids=CASE_IDS)
def test_checkpoint_round_trip_continues_identically(tmp_path, name, kwargs):
    optimum = shifted_optimum(3, 9, 0.0, 2.0)
    objective = lambda x: rastrigin(x, optimum)  # noqa: E731
    original = make(name, 9, 14, 11, **kwargs)
    run(original, objective, 6)

    arrays, scalars = flatten_state("strategy", original.state_dict())
    save_checkpoint(tmp_path / "latest", arrays, {"state": scalars})
    loaded_arrays, meta = load_checkpoint(tmp_path / "latest")
    resumed = make(name, 9, 14, 11, **kwargs)
    resumed.load_state_dict(unflatten_state("strategy", loaded_arrays, meta["state"]))

    for _ in range(6):
        expected, got = original.ask(), resumed.ask()
        np.testing.assert_array_equal(got, expected)
        fitness = objective(expected)
        original.tell(expected, fitness)
        resumed.tell(got, fitness)
    np.testing.assert_array_equal(resumed.mean, original.mean)
    assert resumed.sigma_mean == original.sigma_mean
    assert resumed.generation == original.generation == 12
    assert resumed.best_fitness == original.best_fitness


@pytest.mark.parametrize("name,kwargs", CASES, ids=CASE_IDS)
def test_state_dict_is_plain_data_and_checked_on_load(name, kwargs):
    strategy = make(name, 5, 8, 0, **kwargs)
    arrays, scalars = flatten_state("s", strategy.state_dict())  # raises on anything else
    assert all(isinstance(value, np.ndarray) and not value.dtype.hasobject for value in arrays.values())
    assert all(isinstance(value, (int, float, str)) for value in scalars.values())
    with pytest.raises(ValueError):
        make(name, 6, 8, 0, **kwargs).load_state_dict(strategy.state_dict())


@pytest.mark.parametrize("name,kwargs", CASES, ids=CASE_IDS)
def test_non_finite_fitness_ranks_last(name, kwargs):
    strategy = make(name, 6, 16, 1, **kwargs)
    optimum = np.ones(6)
    for generation in range(15):
        solutions = strategy.ask()
        fitness = sphere(solutions, optimum)
        fitness[generation % 16] = np.nan
        fitness[(generation + 3) % 16] = np.inf  # +inf is "diverged", not "perfect"
        fitness[(generation + 5) % 16] = -np.inf
        strategy.tell(solutions, fitness)
        assert np.isfinite(strategy.best_fitness)
    assert np.all(np.isfinite(strategy.mean)) and np.isfinite(strategy.sigma_mean)
    assert -sphere(strategy.mean, optimum)[0] < 0.5 * 6.0  # still learning despite the noise

    # A generation where everything diverged leaves the distribution alone.
    before = strategy.state_dict()["state"]
    strategy.tell(strategy.ask(), np.full(16, np.nan))
    after = strategy.state_dict()["state"]
    assert after["generation"] == before["generation"] + 1
    np.testing.assert_array_equal(after["mean"], before["mean"])


def test_ranking_helpers():
    fitness = np.array([1.0, np.nan, 3.0, -np.inf, 3.0, np.inf])
    assert fitness_order(fitness).tolist() == [2, 4, 0, 1, 3, 5]
    ranks = centered_ranks(fitness)
    assert ranks.max() == 0.5 and ranks.min() == -0.5
    assert ranks[2] == 0.5 and ranks[5] == -0.5
    assert ranks[1] < ranks[0] and ranks[3] < ranks[0]


def test_openai_es_schedules_and_antithetic_sampling():
    strategy = make("openai-es", 3, 6, 0, init_mean=[1.0, -2.0, 3.0], transition_steps=2)
    solutions = strategy.ask()
    np.testing.assert_allclose(solutions[:3] + solutions[3:], np.tile(2 * strategy.mean, (3, 1)))
    for _ in range(4):
        strategy.tell(strategy.ask(), np.arange(6.0))
    assert strategy.sigma == pytest.approx(0.2 * 0.995 ** (4 / 2))
    assert strategy.learning_rate == pytest.approx(0.1 * 0.999 ** (4 / 2))
    assert exponential_decay(0.2, 0.5, 0.01, 100, 1, 0) == 0.01
    assert exponential_decay(0.2, 0.5, 0.01, 3, 1, 5) == 0.2  # held until transition_begin
    with pytest.raises(ValueError, match="even"):
        make("openai-es", 3, 7, 0)


def test_cma_es_picks_separable_mode_for_large_genomes():
    assert make("cma-es", 1001, 8, 0).diagonal
    assert not make("cma-es", 1000, 8, 0).diagonal
    assert not make("cma-es", 50, 8, 0, diagonal=False, diagonal_threshold=10).diagonal


def test_bad_names_and_hyperparameters():
    for bad in ("no-such-strategy", "nosuchpackage_xyz.module:Thing", "numpy:NoSuchClass", "numpy:ndarray", ":X"):
        with pytest.raises(ValueError) as info:
            make(bad, 4, 8, 0)
        message = str(info.value)
        assert message.startswith("strategy:") and "\n" not in message, message
    with pytest.raises(ValueError, match="simple-es"):
        resolve("nope")  # lists the registered names
    with pytest.raises(ValueError, match="allowed: .*sigma_init"):
        make("simple-es", 4, 8, 0, sigmaa_init=1.0)
    with pytest.raises(ValueError, match="elite_ratio"):
        make("simple-es", 4, 8, 0, elite_ratio=0.0)
    with pytest.raises(ValueError, match="sigma_init"):
        make("cma-es", 4, 8, 0, sigma_init=-1.0)
    with pytest.raises(ValueError, match="population_size"):
        make("simple-es", 4, 1, 0)
    with pytest.raises(ValueError, match="init_mean"):
        make("simple-es", 4, 8, 0, init_mean=np.zeros(3))


USER_STRATEGY = textwrap.dedent(
    """
    import numpy as np
    from engine.strategies.base import Strategy, StrategyState

    class HillClimber(Strategy):
        '''Samples around the best solution seen so far.'''
        name = "hill-climber"

        def __init__(self, num_dims, population_size, seed, init_mean=None, *, radius=0.3):
            self.radius = radius
            super().__init__(num_dims, population_size, seed, init_mean, radius=radius)

        def _initial_state(self, mean):
            return StrategyState(mean=mean, best_solution=mean.copy())

        def _ask(self):
            noise = self.rng.standard_normal((self.population_size, self.num_dims))
            return self.state.mean + self.radius * noise

        def _tell(self, solutions, fitness, order):
            self.state.mean = self.state.best_solution.copy()

        @property
        def sigma_mean(self):
            return self.radius

    class NotAStrategy:
        pass

    raise_on_import = False
    """
)


def test_user_strategy_by_module_path(tmp_path, monkeypatch):
    (tmp_path / "my_user_strategies.py").write_text(USER_STRATEGY)
    (tmp_path / "broken_user_strategy.py").write_text("raise RuntimeError('boom\\nsecond line')\n")
    monkeypatch.syspath_prepend(str(tmp_path))

    strategy = make("my_user_strategies:HillClimber", 5, 10, 0, radius=0.2)
    optimum = np.full(5, 0.7)
    initial_error = -sphere(strategy.mean, optimum)[0]
    run(strategy, lambda x: sphere(x, optimum), 30)
    assert -sphere(strategy.mean, optimum)[0] < 0.5 * initial_error
    assert strategy.sigma_mean == 0.2

    for bad, needle in (
        ("my_user_strategies:NotAStrategy", "not a subclass"),
        ("my_user_strategies:Missing", "no attribute"),
        ("broken_user_strategy:X", "RuntimeError: boom"),
    ):
        with pytest.raises(ValueError, match=needle) as info:
            make(bad, 5, 10, 0)
        assert "\n" not in str(info.value)
    with pytest.raises(ValueError, match="allowed: radius"):
        make("my_user_strategies:HillClimber", 5, 10, 0, sigma=1.0)


@pytest.mark.parametrize("name", sorted(REGISTRY))
def test_hyperparameters_are_one_dataclass_validated_in_one_place(name):
    from engine import config as cfg
    from engine.strategies import hyperparameter_names

    cls = REGISTRY[name]
    assert cls.declares_params()
    defaults = cls.Params.create(name, {})
    assert hyperparameter_names(cls) == cls.Params.names() == list(vars(defaults))
    strategy = make(name, 6, 8, 0)
    assert strategy.params == defaults and strategy.hyperparameters == vars(defaults)
    # the keys of --set strategy.params... are those fields; a bad value or key is one line naming it
    first = cls.Params.names()[0]
    config = cfg.resolve(assignments=(f"strategy.name={name}", f"strategy.params.{first}=0.25"))
    assert config.strategy.params == {first: 0.25}
    for bad, needle in ((f"{first}=-1", first), ("no_such_key=1", "allowed: " + ", ".join(cls.Params.names()))):
        with pytest.raises(cfg.ConfigError, match="strategy.params") as info:
            cfg.resolve(assignments=(f"strategy.name={name}", f"strategy.params.{bad}"))
        assert needle in str(info.value) and "\n" not in str(info.value)


def test_population_checks_of_the_strategy_reach_the_config():
    from engine import config as cfg

    with pytest.raises(cfg.ConfigError, match="strategy.population: .*even"):
        cfg.resolve(assignments=("strategy.name=openai-es", "strategy.population=17"))
    with pytest.raises(ValueError, match="even"):
        make("openai-es", 4, 17, 0)
