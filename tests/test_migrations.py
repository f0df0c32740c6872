"""The schema exists only through migrations: autogenerate finds nothing to add, and
upgrade / downgrade / upgrade work on every backend. A trial may offer 2 or 3 stimuli
(A/B, A/B/C)."""

from __future__ import annotations

from alembic.autogenerate import compare_metadata
from alembic.runtime.migration import MigrationContext
from sqlalchemy import inspect, select

import app.models  # noqa: F401
from app.config import Settings
from app.db import Base, make_engine, make_sessionmaker
from app.migrate import current_revision, downgrade, head_revision, upgrade
from app.models import Choice, Experiment, Participant, Trial, TrialStimulus


def test_models_match_migrations(settings: Settings) -> None:
    engine = make_engine(settings)
    with engine.connect() as conn:
        diff = compare_metadata(
            MigrationContext.configure(conn, opts={"compare_type": True}), Base.metadata
        )
    engine.dispose()
    assert diff == []


def test_upgrade_downgrade_upgrade(settings: Settings) -> None:
    engine = make_engine(settings)
    assert current_revision(engine) == head_revision()
    downgrade(engine, "base")
    tables = set(inspect(engine).get_table_names()) - {"alembic_version"}
    assert tables == set()
    upgrade(engine)
    assert current_revision(engine) == head_revision()
    assert set(Base.metadata.tables) <= set(inspect(engine).get_table_names())
    engine.dispose()


def test_ab_trial_offers_two_stimuli_at_head(settings: Settings, make_stimulus_set) -> None:  # noqa: ANN001
    set_id = make_stimulus_set(n_levels=3)
    engine = make_engine(settings)
    factory = make_sessionmaker(engine)
    with factory() as session:
        from app.models import Stimulus

        stimuli = list(session.scalars(select(Stimulus).where(Stimulus.set_id == set_id)))
        exp = Experiment(slug="ab-test", title="A/B", design="ab")
        session.add(exp)
        session.flush()
        participant = Participant(token="t" * 32, experiment_id=exp.id, experiment_version=1)
        session.add(participant)
        session.flush()
        trial = Trial(participant_id=participant.id, index=0, design="ab")
        session.add(trial)
        session.flush()
        for pos, stim in enumerate(stimuli[:2]):
            session.add(
                TrialStimulus(trial_id=trial.id, position=pos, stimulus_id=stim.id, label="AB"[pos])
            )
        session.add(
            Choice(
                trial_id=trial.id,
                participant_id=participant.id,
                stimulus_id=stimuli[1].id,
                level=stimuli[1].level,
                position=1,
                shown_label="B",
                client_choice_id="c1",
            )
        )
        session.commit()
        offered = session.scalars(
            select(TrialStimulus).where(TrialStimulus.trial_id == trial.id)
        ).all()
        assert [o.label for o in offered] == ["A", "B"]
    engine.dispose()
